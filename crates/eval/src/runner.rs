//! The per-object, per-method loop: plan a batch, judge each trajectory, append.

use std::path::Path;

use benchmark::Benchmark;
use judge::{Judge, ObjectContext};
use mano::{HandLayer, HandModel};
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;
use tpgp_opt::Status;

use crate::methods::PlannerKit;
use crate::records::{Record, Store};
use crate::{EvalError, Method};

/// What to run.
pub struct RunSpec<'a> {
    pub bench: &'a Benchmark,
    pub model: &'a HandModel,
    pub cfg: &'a Config,
    pub methods: Vec<Method>,
    /// Sample indices to evaluate (split and limit already applied).
    pub samples: Vec<usize>,
    /// The trained HPoser, required when a method uses it.
    pub prior: Option<&'a hposer::Hposer>,
    /// HPoser checkpoints by latent size, for the Table IV variants (`tpgp-dzN`).
    pub priors_by_dz: Vec<(u8, &'a hposer::Hposer)>,
    /// The learned refiners' trained networks, each required when a method uses it.
    pub trained: crate::Trained<'a>,
    /// Grid-SDF cache folder.
    pub cache: Option<&'a Path>,
    /// The run's folder (holds `records.jsonl`).
    pub out: &'a Path,
    pub device: Device,
    /// Render the first this many samples of `samples` for every method as PNG figures,
    /// `{out}/renders/{sample:05}_{method}.png` (see [`crate::render`]), for the first
    /// seed.
    pub renders: usize,
    /// Write the first this many samples of `samples` for every method as animated glTF,
    /// `{out}/motions/{sample:05}_{method}.glb` (the straight line beside the plan; see
    /// [`crate::motion`]), for the first seed.
    pub gltf: usize,
    /// Write the planned frames of the first this many samples of `samples` for every
    /// method and seed as HDF5, `{out}/trajectories/{sample:05}_s{seed}_{method}.h5`
    /// ([`mano::pose::write_trajectory`]: `frames` `[T + 1, 51]`, the `start` and the
    /// input `target`), for analysing the motions themselves (h5py reads them).
    pub trajectories: usize,
    /// Evaluation seeds ([`benchmark::Benchmark::target_for_seed`]); empty = the
    /// benchmark's own seed only (its stored targets).
    pub seeds: Vec<u64>,
}

fn grasp_name(s: &benchmark::Sample) -> String {
    s.kind.map(|k| k.name().to_owned()).unwrap_or_default()
}

/// Fills the grasp type of records that lack it (written before records kept it) from
/// the benchmark they were run on; a record whose sample it does not have is left as is.
pub fn fill_grasp_types(records: &mut [Record], bench: &Benchmark) {
    for r in records.iter_mut().filter(|r| r.grasp.is_empty()) {
        if let Some(s) = bench.samples.get(r.sample) {
            r.grasp = grasp_name(s);
        }
    }
}

pub(crate) fn status_name(s: &Status) -> String {
    match s {
        Status::Converged => "converged".into(),
        Status::MaxIterations => "max-iterations".into(),
        Status::Failed(why) => format!("failed: {why}"),
    }
}

/// `{out}/{name}`, made when missing.
fn sub_dir(spec: &RunSpec<'_>, name: &str) -> Result<std::path::PathBuf, EvalError> {
    let dir = spec.out.join(name);
    std::fs::create_dir_all(&dir).map_err(|e| EvalError::File {
        path: dir.clone(),
        message: e.to_string(),
    })?;
    Ok(dir)
}

/// `{out}/motions/{sample:05}_{method}.glb`: the straight line from the same start to the
/// same input target (row `j` of `start` / `target`) beside the method's plan.
#[allow(clippy::too_many_arguments)]
fn write_motion(
    spec: &RunSpec<'_>,
    judge: &Judge<'_>,
    ctx: &ObjectContext,
    object: &mesh::TriMesh,
    m: Method,
    sample: usize,
    planned: &judge::Posed,
    start: &Tensor,
    target: &Tensor,
    j: usize,
) -> Result<(), EvalError> {
    let dir = sub_dir(spec, "motions")?;
    let mut motions = Vec::new();
    if m != Method::Linear {
        let row = |t: &Tensor| t.get(j as i64).unsqueeze(0).to_device(tch::Device::Cpu);
        // `linear` gives frames + 1 poses (both ends).
        let frames = planned.vertices.len().saturating_sub(1);
        let line = tpgp_opt::mapping::linear(&row(start), &row(target), frames);
        let line = judge.pose(&line)?;
        if let Some(l) = line.first() {
            motions.push(crate::motion::motion(
                spec.model,
                ctx,
                &l.vertices,
                "straight line",
            )?);
        }
    }
    motions.push(crate::motion::motion(
        spec.model,
        ctx,
        &planned.vertices,
        &m.name(),
    )?);
    let path = dir.join(format!("{sample:05}_{}.glb", m.name()));
    crate::motion::write(&path, spec.model, object, motions, spec.cfg.data.fps)
}

/// `{out}/trajectories/{sample:05}_s{seed}_{method}.h5`: row `j` of the plan's `frames`
/// (`[B, T + 1, 51]`), `start` and `target` (`[B, 51]`).
fn write_frames(
    spec: &RunSpec<'_>,
    (m, sample, seed): (Method, usize, u64),
    frames: &Tensor,
    start: &Tensor,
    target: &Tensor,
    j: usize,
) -> Result<(), EvalError> {
    let dir = sub_dir(spec, "trajectories")?;
    let row = |t: &Tensor| -> Result<Vec<f64>, EvalError> {
        let r = t.get(j as i64).to_kind(Kind::Double).to_device(Device::Cpu);
        Ok(Vec::try_from(r.flatten(0, -1))?)
    };
    let pose = |v: &[f64]| -> [f64; 51] { std::array::from_fn(|k| v[k]) };
    let f = row(frames)?;
    let f: Vec<[f64; 51]> = f.chunks_exact(51).map(pose).collect();
    let path = dir.join(format!("{sample:05}_s{seed}_{}.h5", m.name()));
    mano::pose::write_trajectory(&path, &f, &pose(&row(start)?), &pose(&row(target)?))?;
    Ok(())
}

/// Runs every pending (method, sample) of `spec`, calling `progress` after each record;
/// returns the store with old and new records, its folder no longer locked.
pub fn run(
    spec: &RunSpec<'_>,
    mut progress: impl FnMut(&Record, usize, usize),
) -> Result<Store, EvalError> {
    let cfg = spec.cfg;
    let bench = spec.bench;
    let layer = HandLayer::new(spec.model, spec.device, Kind::Float, true)?;
    let mut kit = PlannerKit::new(
        spec.model,
        &layer,
        cfg,
        spec.prior,
        spec.priors_by_dz.clone(),
        spec.device,
    );
    kit.trained = spec.trained;
    kit.check(&spec.methods)?;
    if let Some(&bad) = spec.samples.iter().find(|&&i| i >= bench.samples.len()) {
        return Err(EvalError::Input(format!(
            "sample {bad} does not exist (the benchmark has {})",
            bench.samples.len()
        )));
    }
    let mut store = Store::open(spec.out)?;
    crate::RunInputs::of(spec)?.check_or_write(spec.out, !store.records.is_empty())?;
    let done = store.done();
    let seeds = if spec.seeds.is_empty() {
        vec![bench.seed]
    } else {
        spec.seeds.clone()
    };
    let total = spec.methods.len() * spec.samples.len() * seeds.len();
    let mut finished = spec
        .methods
        .iter()
        .flat_map(|m| {
            let seeds = &seeds;
            spec.samples
                .iter()
                .flat_map(move |&s| seeds.iter().map(move |&k| (m.name(), s, k)))
        })
        .filter(|k| done.contains(k))
        .count();
    let judge = Judge::new(spec.model, cfg)?;
    for (oi, obj) in bench.objects.iter().enumerate() {
        let mine: Vec<usize> = spec
            .samples
            .iter()
            .copied()
            .filter(|&i| bench.samples[i].object == oi)
            .collect();
        let pending = |m: Method, seed: u64| -> Vec<usize> {
            mine.iter()
                .copied()
                .filter(|&i| !done.contains(&(m.name(), i, seed)))
                .collect()
        };
        if seeds
            .iter()
            .all(|&k| spec.methods.iter().all(|&m| pending(m, k).is_empty()))
        {
            continue;
        }
        let grid = sdf::grid::planner_grid(&obj.mesh, &obj.name, &cfg.grid, spec.cache)?;
        let ctx = ObjectContext::new(&obj.mesh, &obj.name, cfg)?;
        for (&seed, &m) in seeds
            .iter()
            .flat_map(|k| spec.methods.iter().map(move |m| (k, m)))
        {
            let todo = pending(m, seed);
            if todo.is_empty() {
                continue;
            }
            let n = todo.len() as i64;
            let rows = |get: fn(&benchmark::Sample) -> &[f64; 51]| {
                let v: Vec<f64> = todo.iter().flat_map(|&i| *get(&bench.samples[i])).collect();
                Tensor::from_slice(&v)
                    .view([n, 51])
                    .to_kind(Kind::Float)
                    .to_device(spec.device)
            };
            let start = rows(|x| &x.start);
            let targets: Vec<f64> = todo
                .iter()
                .flat_map(|&i| bench.target_for_seed(i, seed, &cfg.data))
                .collect();
            let target = Tensor::from_slice(&targets)
                .view([n, 51])
                .to_kind(Kind::Float)
                .to_device(spec.device);
            let planner = kit.planner(m, seed)?;
            let grids: Vec<&sdf::grid::GridData> = (0..n).map(|_| &grid).collect();
            let field = sdf::GridSdf::new(&grids, spec.device, Kind::Float)?;
            let plan = planner.plan_batch(&field, &start, &target)?;
            let seconds = plan.seconds / n as f64;
            let status: Vec<String> = match m {
                Method::Linear => vec!["-".to_owned(); todo.len()],
                _ => plan.status.iter().map(status_name).collect(),
            };
            // Palm centres of the last frame, the input target and the ground truth.
            let last: Vec<f64> = Vec::try_from(
                plan.frames
                    .select(1, plan.frames.size()[1] - 1)
                    .to_kind(Kind::Double)
                    .flatten(0, -1),
            )?;
            let rest = spec.model.rest_joints();
            let (palm, wrist) = (mano::HandModel::palm_of(&rest).0, rest[0]);
            let centre = |p: &[f64]| -> [f64; 3] {
                let mut q = [0.0; 51];
                q.copy_from_slice(p);
                benchmark::motion::palm_centre(&q, palm, wrist)
            };
            let moved: Vec<(f64, f64)> = todo
                .iter()
                .enumerate()
                .map(|(j, &i)| {
                    let end = centre(&last[51 * j..51 * (j + 1)]);
                    let dist =
                        |p: &[f64]| mesh::vec3::norm(mesh::vec3::sub(end, centre(p))) * 100.0;
                    (
                        dist(&targets[51 * j..51 * (j + 1)]),
                        dist(&bench.samples[i].gt),
                    )
                })
                .collect();
            let posed = judge.pose(&plan.frames).map_err(|e| {
                EvalError::Input(format!("method {} on object {}: {e}", m.name(), obj.name))
            })?;
            let records: Vec<Record> = judge
                .score_all(&ctx, &posed)?
                .into_iter()
                .zip(&todo)
                .zip(&status)
                .zip(&moved)
                .map(|(((sc, &i), st), &(target_moved, from_gt))| {
                    let part = sc
                        .first_touch
                        .and_then(|t| mano::Part::of_joint(t.1))
                        .map_or(String::new(), |p| p.name().to_owned());
                    let planned = crate::records::Planned {
                        method: m.name(),
                        sample: i,
                        seed,
                        object: obj.name.clone(),
                        family: obj.family.clone(),
                        grasp: grasp_name(&bench.samples[i]),
                        seconds,
                        batch: todo.len(),
                        status: st.clone(),
                        target_moved_cm: Some(target_moved),
                        from_gt_cm: Some(from_gt),
                    };
                    Record::of(planned, &sc, part)
                })
                .collect();
            let first = |k: usize| -> Vec<usize> {
                if seed == seeds[0] {
                    spec.samples.iter().copied().take(k).collect()
                } else {
                    Vec::new()
                }
            };
            let (shown, animated) = (first(spec.renders), first(spec.gltf));
            let dumped: Vec<usize> = spec
                .samples
                .iter()
                .copied()
                .take(spec.trajectories)
                .collect();
            for (j, (p, &i)) in posed.iter().zip(&todo).enumerate() {
                if dumped.contains(&i) {
                    write_frames(spec, (m, i, seed), &plan.frames, &start, &target, j)?;
                }
                if animated.contains(&i) {
                    write_motion(spec, &judge, &ctx, &obj.mesh, m, i, p, &start, &target, j)?;
                }
                if shown.contains(&i) {
                    let dir = sub_dir(spec, "renders")?;
                    let panel =
                        crate::render::panel(spec.model, &obj.mesh, &ctx.exact, &p.vertices);
                    let png = dir.join(format!("{i:05}_{}.png", m.name()));
                    crate::render::write_png(&png, &[panel], Default::default())?;
                }
            }
            store.append(&records)?;
            for r in &records {
                finished += 1;
                progress(r, finished, total);
            }
        }
    }
    Ok(store.unlocked())
}
