//! The per-object, per-method loop: plan a batch, judge each trajectory, append.

use std::path::Path;

use datasets::Benchmark;
use mano::{HandLayer, HandModel, HandParams};
use rayon::prelude::*;
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;
use tpgp_opt::{Planner, Status, TrajectoryPlanner, attraction_vertices};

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
    /// Grid-SDF cache folder.
    pub cache: Option<&'a Path>,
    /// The run's folder (holds `records.jsonl`).
    pub out: &'a Path,
    pub device: Device,
    /// Render the first this many samples of `samples` for every method as PNG figures,
    /// `{out}/renders/{sample:05}_{method}.png` (see [`crate::render`]), for the first
    /// seed.
    pub renders: usize,
    /// Evaluation seeds ([`datasets::Benchmark::target_for_seed`]); empty = the
    /// benchmark's own seed only (its stored targets).
    pub seeds: Vec<u64>,
}

/// Everything judged on one planned trajectory, from plain data (no tensors), so that
/// trajectories are judged in parallel.
pub(crate) struct Judged {
    pub vertices: Vec<Vec<[f64; 3]>>,
    pub keypoints: Vec<Vec<[f64; 3]>>,
    pub frames: Vec<sim::HandFrame>,
}

/// Vertices, keypoints and link frames of every pose of `[B, F, 51]` trajectories (f64,
/// CPU) — what the metrics and physics judge.
pub(crate) fn judge_inputs(
    model: &HandModel,
    exact_layer: &HandLayer,
    frames: &Tensor,
) -> Result<Vec<Judged>, EvalError> {
    let nv = model.num_vertices();
    let fr = frames.size()[1];
    let out = posed(exact_layer, frames)?;
    let verts = points(&out.vertices, nv * fr as usize)?;
    let keys = points(&out.keypoints, 21 * fr as usize)?;
    let rot: Vec<f64> = Vec::try_from(out.joint_rotations.flatten(0, -1))?;
    let tr: Vec<f64> = Vec::try_from(out.joint_translations.flatten(0, -1))?;
    let links = sim::hand_frames(&rot, &tr)?;
    let per = fr as usize;
    Ok((0..frames.size()[0] as usize)
        .map(|k| Judged {
            vertices: verts[k].chunks(nv).map(<[_]>::to_vec).collect(),
            keypoints: keys[k].chunks(21).map(<[_]>::to_vec).collect(),
            frames: links[k * per..(k + 1) * per].to_vec(),
        })
        .collect())
}

fn status_name(s: &Status) -> String {
    match s {
        Status::Converged => "converged".into(),
        Status::MaxIterations => "max-iterations".into(),
        Status::Failed(why) => format!("failed: {why}"),
    }
}

fn posed(layer: &HandLayer, poses: &Tensor) -> Result<mano::HandOutput, EvalError> {
    Ok(layer.forward(&HandParams {
        transl: &poses.narrow(-1, 0, 3),
        global_orient: &poses.narrow(-1, 3, 3),
        hand_pose: &poses.narrow(-1, 6, 45),
        betas: None,
    })?)
}

fn points(t: &Tensor, per: usize) -> Result<Vec<Vec<[f64; 3]>>, EvalError> {
    let v: Vec<f64> = Vec::try_from(t.to_kind(Kind::Double).flatten(0, -1))?;
    Ok(v.chunks(per * 3)
        .map(|c| c.chunks(3).map(|x| [x[0], x[1], x[2]]).collect())
        .collect())
}

/// The grid SDF planners use for an object (the synthesiser's).
pub use datasets::synth::object_grid;

/// Runs every pending (method, sample) of `spec`, calling `progress` after each record;
/// returns the store with old and new records.
pub fn run(
    spec: &RunSpec<'_>,
    mut progress: impl FnMut(&Record, usize, usize),
) -> Result<Store, EvalError> {
    let cfg = spec.cfg;
    let b = spec.bench;
    if spec.methods.iter().any(|m| m.uses_hposer()) && spec.prior.is_none() {
        return Err(EvalError::Input(
            "a method uses HPoser but no checkpoint was given".into(),
        ));
    }
    if let Some(n) = spec
        .methods
        .iter()
        .filter_map(|m| m.dim_z())
        .find(|n| !spec.priors_by_dz.iter().any(|(d, _)| d == n))
    {
        return Err(EvalError::Input(format!(
            "method tpgp-dz{n} needs an HPoser checkpoint with dz {n}"
        )));
    }
    if let Some(&bad) = spec.samples.iter().find(|&&i| i >= b.samples.len()) {
        return Err(EvalError::Input(format!(
            "sample {bad} does not exist (the benchmark has {})",
            b.samples.len()
        )));
    }
    let mut store = Store::open(spec.out)?;
    crate::RunInputs::of(spec)?.check_or_write(spec.out, !store.records.is_empty())?;
    let done = store.done();
    let seeds = if spec.seeds.is_empty() {
        vec![b.seed]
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
    let layer = HandLayer::new(spec.model, spec.device, Kind::Float, true)?;
    let exact_layer = HandLayer::new(spec.model, Device::Cpu, Kind::Double, true)?;
    let attraction =
        attraction_vertices(spec.model, spec.cfg.jto.attraction).to_device(spec.device);
    let rig = sim::HandRig::new(spec.model);
    for (oi, obj) in b.objects.iter().enumerate() {
        let mine: Vec<usize> = spec
            .samples
            .iter()
            .copied()
            .filter(|&i| b.samples[i].object == oi)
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
        let grid = object_grid(&obj.mesh, &obj.name, cfg, spec.cache)?;
        let exact = sdf::ExactSdf::new(&obj.mesh, &obj.name)?;
        let voxels = metrics::VoxelisedObject::new(&obj.mesh, cfg.metrics.voxel_size)?;
        let shape = sim::ObjectShape::new(&obj.mesh, &obj.name)?;
        for (&seed, &m) in seeds
            .iter()
            .flat_map(|k| spec.methods.iter().map(move |m| (k, m)))
        {
            let todo = pending(m, seed);
            if todo.is_empty() {
                continue;
            }
            let n = todo.len() as i64;
            let rows = |get: fn(&datasets::Sample) -> &[f64; 51]| {
                let v: Vec<f64> = todo.iter().flat_map(|&i| *get(&b.samples[i])).collect();
                Tensor::from_slice(&v)
                    .view([n, 51])
                    .to_kind(Kind::Float)
                    .to_device(spec.device)
            };
            let start = rows(|x| &x.start);
            let targets: Vec<f64> = todo
                .iter()
                .flat_map(|&i| b.target_for_seed(i, seed, &cfg.data))
                .collect();
            let target = Tensor::from_slice(&targets)
                .view([n, 51])
                .to_kind(Kind::Float)
                .to_device(spec.device);
            let mut jto = cfg.jto.clone();
            let mut prior = None;
            if let Method::Tpgp { hposer, jto: j } = m {
                jto.enabled = j;
                prior = if hposer { spec.prior } else { None };
            }
            if let Some(n) = m.dim_z() {
                prior = spec
                    .priors_by_dz
                    .iter()
                    .find(|(d, _)| *d == n)
                    .map(|(_, p)| *p);
            }
            let costs = Planner {
                layer: &layer,
                planner: &cfg.planner,
                jto: &jto,
                attraction: attraction.shallow_clone(),
                prior,
            };
            let planner: Box<dyn TrajectoryPlanner + '_> = match m {
                Method::Linear => Box::new(baselines::Linear {
                    frames: cfg.planner.frames,
                }),
                Method::Tpgp { .. } | Method::TpgpDz(_) => Box::new(costs),
                Method::Chomp { jto } => Box::new(baselines::Chomp {
                    costs: &costs,
                    cfg: &cfg.chomp,
                    jto,
                    covariant: true,
                }),
                Method::Cem => Box::new(baselines::Cem {
                    costs: &costs,
                    cfg: &cfg.cem,
                    seed,
                }),
            };
            let grids: Vec<&sdf::grid::GridData> = (0..n).map(|_| &grid).collect();
            let field = sdf::GridSdf::new(&grids, spec.device, Kind::Float)?;
            let plan = planner.plan_batch(&field, &start, &target)?;
            let seconds = plan.seconds / n as f64;
            let status: Vec<String> = match m {
                Method::Linear => vec!["-".to_owned(); todo.len()],
                _ => plan.status.iter().map(status_name).collect(),
            };
            let frames = plan.frames;
            let frames = frames.to_device(Device::Cpu).to_kind(Kind::Double);
            if !bool::try_from(frames.isfinite().all())? {
                return Err(EvalError::Input(format!(
                    "method {} produced a non-finite trajectory on object {}",
                    m.name(),
                    obj.name
                )));
            }
            let judged = judge_inputs(spec.model, &exact_layer, &frames)?;
            let model = spec.model;
            let records: Vec<Result<Record, EvalError>> = judged
                .par_iter()
                .zip(&todo)
                .zip(&status)
                .map(|((j, &i), st)| {
                    let meshes: Vec<mesh::TriMesh> = j
                        .vertices
                        .iter()
                        .map(|v| metrics::closed_hand(model, v))
                        .collect();
                    let pv = metrics::penetration_volumes(&meshes, &voxels)?;
                    let se = metrics::smooth_error(&j.keypoints, cfg.metrics.fps)?;
                    let lastv = &j.vertices[j.vertices.len() - 1];
                    let c = metrics::contact(lastv, &exact, cfg.metrics.contact_tolerance);
                    let sd = sim::simulation_displacement(
                        &sim::hand_link_hulls(model, lastv),
                        &shape,
                        &cfg.sim,
                    )?;
                    let lift =
                        sim::lift_test(&rig, &j.frames, &shape, cfg.data.fps, &cfg.sim, false)?;
                    Ok(Record {
                        method: m.name(),
                        sample: i,
                        seed,
                        object: obj.name.clone(),
                        success: lift.success,
                        outcome: format!("{:?}", lift.outcome),
                        tpv_cm3: pv.tpv_cm3,
                        gpv_cm3: pv.gpv_cm3,
                        tpv_surface_cm3: Some(pv.tpv_surface_cm3),
                        gpv_surface_cm3: Some(pv.gpv_surface_cm3),
                        se_cm_s3: se,
                        in_contact: c.in_contact,
                        max_depth_mm: c.max_depth_cm * 10.0,
                        sd_cm: sd.sd_cm,
                        seconds,
                        batch: todo.len(),
                        status: st.clone(),
                    })
                })
                .collect();
            let records: Vec<Record> = records.into_iter().collect::<Result<_, _>>()?;
            let shown: Vec<usize> = if seed == seeds[0] {
                spec.samples.iter().copied().take(spec.renders).collect()
            } else {
                Vec::new()
            };
            for (j, &i) in judged.iter().zip(&todo) {
                if shown.contains(&i) {
                    let dir = spec.out.join("renders");
                    std::fs::create_dir_all(&dir).map_err(|e| EvalError::File {
                        path: dir.clone(),
                        message: e.to_string(),
                    })?;
                    let panel = crate::render::panel(model, &obj.mesh, &exact, &j.vertices);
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
    Ok(store)
}
