//! The performance report (`tpgp bench`): every stage of TPGP timed on
//! the benchmark's own problems, whole trajectories at B = 1 and batched, the baselines
//! in the same run, the physics and voxel metrics, and a FLOP estimate per iteration
//! against this machine's measured matmul rate.
//!
//! Timing: one warm-up call, then repetitions until a time budget is spent (at least
//! three); the median is reported. Planner times are wall clock around `plan_batch`,
//! setup (grids, checkpoint) excluded, as in the runner's Times column.

use std::time::Instant;

use benchmark::Benchmark;
use judge::{Judge, ObjectContext};
use mano::HandModel;
use rayon::prelude::*;
use serde::Serialize;
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;
use tpgp_opt::{TrajectoryPlanner, costs, mapping};

use crate::methods::PlannerKit;
use crate::{EvalError, Method};

/// The paper's per-trajectory times on an RTX 3090 (Sec. IV), for reference only.
pub const PAPER_TPGP_S: f64 = 4.28;
pub const PAPER_CHOMP_S: f64 = 3.71;

/// What to measure on.
pub struct BenchSpec<'a> {
    pub bench: &'a Benchmark,
    pub model: &'a HandModel,
    pub cfg: &'a Config,
    /// The trained HPoser the planner uses.
    pub prior: &'a hposer::Hposer,
    /// The learned refiners' trained networks: each refiner given is timed beside JTO
    /// alone.
    pub trained: crate::Trained<'a>,
    /// Sample indices (the test split); cycled to fill the large batch.
    pub samples: Vec<usize>,
    /// The large batch (64 in the report).
    pub batch: i64,
    /// How many problems are planned one at a time for the B = 1 figures.
    pub singles: usize,
    /// Seconds spent repeating each micro-benchmark (≥ 3 repetitions regardless).
    pub budget_s: f64,
    pub cache: Option<&'a std::path::Path>,
    pub device: Device,
}

/// The machine and software the numbers come from.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub cpu: String,
    pub logical_cores: usize,
    pub torch_threads: i32,
    pub rayon_threads: usize,
    pub libtorch: String,
    pub device: String,
    /// Single-precision matmul rate (1024³, median), the FLOP bound's divisor: the
    /// best of the measurements at the run's start and end (`matmul_gflops_runs`), so
    /// that a slow moment of a shared machine cannot make the bound easier to meet.
    pub matmul_gflops: f64,
    /// Each measurement of the rate, in order.
    pub matmul_gflops_runs: Vec<f64>,
}

/// One measured item.
#[derive(Debug, Clone, Serialize)]
pub struct Entry {
    pub group: String,
    pub name: String,
    /// Problems (or poses / points, as the name says) per call.
    pub batch: i64,
    pub reps: usize,
    pub median_s: f64,
    pub min_s: f64,
    /// The median divided by the number of trajectories, for planners.
    pub per_trajectory_s: Option<f64>,
    /// Estimated floating-point operations per call, where counted.
    pub gflop: Option<f64>,
    pub note: String,
}

/// The FLOP count of one TPGP iteration (trajectory step + JTO step), per sample.
#[derive(Debug, Clone, Serialize)]
pub struct Estimate {
    pub frames: i64,
    pub vertices: i64,
    pub hidden: i64,
    pub dim_z: i64,
    pub decoder_mflop_per_pose: f64,
    pub hand_mflop_per_pose: f64,
    pub lookup_mflop_per_pose: f64,
    /// Forward + backward of the trajectory step plus one JTO step, per sample.
    pub mflop_per_iteration: f64,
    /// Bytes of the largest intermediates written and read per iteration, per sample.
    pub mbytes_per_iteration: f64,
    pub formula: String,
}

/// A target of the issue, met or not, with the numbers.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    pub what: String,
    pub measured: String,
    pub target: String,
    /// `None` for a line that only explains.
    pub met: Option<bool>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub machine: Machine,
    pub entries: Vec<Entry>,
    pub estimate: Estimate,
    /// Peak resident memory per configuration (empty where `/proc` cannot be read).
    pub memory: Vec<Memory>,
    pub checks: Vec<Check>,
}

/// The process's peak resident memory while one configuration ran, the heap's free
/// memory returned and the peak reset just before it: what that configuration needs
/// on top of `baseline_bytes` (libtorch, the benchmark, the grids, the prior), both
/// included in `peak_bytes`.
#[derive(Debug, Clone, Serialize)]
pub struct Memory {
    pub name: String,
    pub peak_bytes: u64,
    pub baseline_bytes: u64,
}

/// [`Memory`] of `f`; `None` where the peak cannot be reset or read (not Linux).
fn peak_memory<F>(name: &str, f: F) -> Result<Option<Memory>, EvalError>
where
    F: FnOnce() -> Result<(), EvalError>,
{
    tensors::release_free_memory();
    let baseline = util::mem::rss_bytes();
    let reset = util::mem::reset_peak();
    f()?;
    Ok(match (reset, baseline, util::mem::peak_rss_bytes()) {
        (true, Some(b), Some(p)) => Some(Memory {
            name: name.into(),
            peak_bytes: p,
            baseline_bytes: b,
        }),
        _ => None,
    })
}

/// Median and minimum seconds of `f` after one warm-up call.
fn time<F>(budget_s: f64, mut f: F) -> Result<(usize, f64, f64), EvalError>
where
    F: FnMut() -> Result<(), EvalError>,
{
    f()?;
    let mut ts = Vec::new();
    let clock = Instant::now();
    while ts.len() < 3 || (clock.elapsed().as_secs_f64() < budget_s && ts.len() < 1000) {
        let t = Instant::now();
        f()?;
        ts.push(t.elapsed().as_secs_f64());
    }
    ts.sort_by(f64::total_cmp);
    Ok((ts.len(), ts[ts.len() / 2], ts[0]))
}

fn libtorch_version() -> String {
    let from_env = std::env::var_os("LIBTORCH").map(std::path::PathBuf::from);
    let read = from_env.as_ref().and_then(|p| {
        let text = std::fs::read_to_string(p.join("version.py")).ok()?;
        let line = text.lines().find(|l| l.starts_with("__version__"))?;
        Some(line.split('\'').nth(1)?.to_owned())
    });
    match (read, from_env) {
        (Some(v), Some(p)) => format!("{v} ({})", p.display()),
        (None, Some(p)) => format!("unknown version at {}", p.display()),
        _ => "unknown (LIBTORCH not set)".into(),
    }
}

fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_owned())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_owned())
}

fn matmul_rate(device: Device, budget_s: f64) -> Result<f64, EvalError> {
    let n = 1024;
    let a = Tensor::randn([n, n], (Kind::Float, device));
    let b = Tensor::randn([n, n], (Kind::Float, device));
    let (_, med, _) = time(budget_s, || {
        let c = a.matmul(&b);
        // Forces completion on asynchronous devices.
        let _ = f64::try_from(c.sum(Kind::Float))?;
        Ok(())
    })?;
    Ok(2.0 * (n * n * n) as f64 / med / 1e9)
}

impl Estimate {
    /// Counts multiply-adds of the matmuls (2 FLOP each); elementwise work and the
    /// kinematic chain (16 joints) are small beside them and left out. Backward through
    /// frozen weights costs about one forward (the input gradient only). The pose blend
    /// (135 → 3V) counts only for a model that has one (`pose_blend`; the open hand has
    /// none, real MANO has).
    fn new(frames: i64, vertices: i64, hidden: i64, dim_z: i64, pose_blend: bool) -> Self {
        let v = vertices as f64;
        let h = hidden as f64;
        let dec = 2.0 * (dim_z as f64 * h + h * h + h * 90.0) / 1e6;
        // pose blend, skinning weights on 3×3 and translations, apply.
        let blend = if pose_blend { 135.0 * 3.0 * v } else { 0.0 };
        let hand = 2.0 * (blend + v * 16.0 * 9.0 + v * 16.0 * 3.0 + v * 9.0) / 1e6;
        // trilinear: 8 corners, ~4 FLOP each, + clamping and the outside term.
        let lookup = 40.0 * v / 1e6;
        let per_pose = dec + hand + lookup;
        let f = frames as f64;
        let per_iter = 2.0 * per_pose * f + 2.0 * per_pose;
        // [V,3,3] skinning transforms, posed vertices and the pose-blend output per pose,
        // f32, written in the forward, read in the backward (×3).
        let bytes = 3.0 * 4.0 * (9.0 * v + 3.0 * v + 3.0 * v + 3.0 * v) * (f + 1.0) / 1e6;
        Self {
            frames,
            vertices,
            hidden,
            dim_z,
            decoder_mflop_per_pose: dec,
            hand_mflop_per_pose: hand,
            lookup_mflop_per_pose: lookup,
            mflop_per_iteration: per_iter,
            mbytes_per_iteration: bytes,
            formula: "per pose: decoder 2(dz·H + H² + 90H), hand 2(135·3V + 144V + 48V + 9V) \
                      (the 135·3V pose blend only for a model with one), lookup 40V; \
                      per iteration and sample: 2 × (T+1) poses (forward + backward) + 2 poses (JTO)"
                .into(),
        }
    }
}

/// The benchmark's problems `[n, 51]` (start, target) with one grid each.
struct Problems {
    start: Tensor,
    target: Tensor,
    grids: Vec<sdf::grid::GridData>,
    /// Which grid answers each problem.
    grid_of: Vec<usize>,
    /// Each problem's object (index into the benchmark's objects).
    object_of: Vec<usize>,
}

impl Problems {
    fn new(spec: &BenchSpec<'_>, n: usize) -> Result<Self, EvalError> {
        let bench = spec.bench;
        if spec.samples.is_empty() {
            return Err(EvalError::Input(
                "the benchmark has no samples to time".into(),
            ));
        }
        let mut grids = Vec::new();
        let mut by_object = std::collections::BTreeMap::new();
        let mut grid_of = Vec::new();
        let mut object_of = Vec::new();
        let (mut s, mut t) = (Vec::new(), Vec::new());
        for k in 0..n {
            let i = spec.samples[k % spec.samples.len()];
            let smp = &bench.samples[i];
            let g = match by_object.get(&smp.object) {
                Some(&g) => g,
                None => {
                    let o = &bench.objects[smp.object];
                    grids.push(sdf::grid::planner_grid(
                        &o.mesh,
                        &o.name,
                        &spec.cfg.grid,
                        spec.cache,
                    )?);
                    by_object.insert(smp.object, grids.len() - 1);
                    grids.len() - 1
                }
            };
            grid_of.push(g);
            object_of.push(smp.object);
            s.extend_from_slice(&smp.start);
            t.extend_from_slice(&smp.target);
        }
        let rows = |v: &[f64]| {
            Tensor::from_slice(v)
                .view([n as i64, 51])
                .to_kind(Kind::Float)
                .to_device(spec.device)
        };
        Ok(Self {
            start: rows(&s),
            target: rows(&t),
            grids,
            grid_of,
            object_of,
        })
    }

    /// The grids of problems `range` with the device's default lookup backend.
    fn field(
        &self,
        range: std::ops::Range<usize>,
        device: Device,
    ) -> Result<sdf::GridSdf, EvalError> {
        let backend = sdf::GridSdf::default_backend(device);
        self.field_with(range, device, backend)
    }

    fn field_with(
        &self,
        range: std::ops::Range<usize>,
        device: Device,
        backend: sdf::grid::Backend,
    ) -> Result<sdf::GridSdf, EvalError> {
        let g: Vec<&sdf::grid::GridData> = range.map(|k| &self.grids[self.grid_of[k]]).collect();
        Ok(sdf::GridSdf::with_backend(
            &g,
            device,
            Kind::Float,
            backend,
        )?)
    }

    fn rows(&self, range: std::ops::Range<usize>) -> (Tensor, Tensor) {
        let (a, n) = (range.start as i64, (range.end - range.start) as i64);
        (self.start.narrow(0, a, n), self.target.narrow(0, a, n))
    }
}

struct Recorder<'a> {
    budget_s: f64,
    entries: Vec<Entry>,
    progress: &'a mut dyn FnMut(&Entry),
}

impl Recorder<'_> {
    #[allow(clippy::too_many_arguments)]
    fn add<F>(
        &mut self,
        group: &str,
        name: &str,
        batch: i64,
        trajectories: Option<i64>,
        gflop: Option<f64>,
        note: &str,
        f: F,
    ) -> Result<f64, EvalError>
    where
        F: FnMut() -> Result<(), EvalError>,
    {
        let (reps, median_s, min_s) = time(self.budget_s, f)?;
        let e = Entry {
            group: group.into(),
            name: name.into(),
            batch,
            reps,
            median_s,
            min_s,
            per_trajectory_s: trajectories.map(|n| median_s / n as f64),
            gflop,
            note: note.into(),
        };
        self.push(e);
        Ok(median_s)
    }

    /// An entry measured by other means.
    fn push(&mut self, e: Entry) {
        (self.progress)(&e);
        self.entries.push(e);
    }
}

/// Runs every measurement; `progress` sees each entry as it is taken.
pub fn run(spec: &BenchSpec<'_>, progress: &mut dyn FnMut(&Entry)) -> Result<Report, EvalError> {
    let cfg = spec.cfg;
    let dev = spec.device;
    let big = spec.batch.max(1);
    let singles = spec.singles.max(1);
    let probs = Problems::new(spec, (big as usize).max(singles))?;
    let layer = mano::HandLayer::new(spec.model, dev, Kind::Float, true)?;
    let mut kit = PlannerKit::new(spec.model, &layer, cfg, Some(spec.prior), Vec::new(), dev);
    kit.trained = spec.trained;
    let nv = spec.model.num_vertices() as i64;
    let frames = cfg.planner.frames as i64 + 1;
    let first_rate = matmul_rate(dev, spec.budget_s)?;
    let estimate = Estimate::new(
        frames,
        nv,
        spec.prior.hidden,
        spec.prior.dim_z,
        spec.model.posedirs.is_some(),
    );
    let mut rec = Recorder {
        budget_s: spec.budget_s,
        entries: Vec::new(),
        progress,
    };
    let tpgp = kit.tpgp(Some(spec.prior));

    // Building blocks, at the sizes one iteration uses (B × (T + 1) poses).
    for b in [1, big] {
        let field = probs.field(0..b as usize, dev)?;
        let (s, t) = probs.rows(0..b as usize);
        let (s, t) = tch::no_grad(|| (tpgp.encode(&s), tpgp.encode(&t)));
        let dim = tpgp.dim();
        let al = Tensor::from_slice(&cfg.planner.initial_logits(dim as usize))
            .to_kind(Kind::Float)
            .to_device(dev)
            .view([1, 2 * dim])
            .repeat([b, 1])
            .set_requires_grad(true);
        let (a, l) = (al.narrow(1, 0, dim), al.narrow(1, dim, dim));
        let x = mapping::times(cfg.planner.frames, Kind::Float, dev);
        let poses = b * frames;
        let e = &estimate;
        let g = |mflop: f64| Some(mflop * poses as f64 / 1e3);
        let grp = format!("TPGP iteration stages, B = {b} ({poses} poses)");
        let f = mapping::trajectory(&s, &t, &a, &l, &x, (&cfg.planner).into());
        rec.add(
            &grp,
            "mapping F and frames (Eq. 1–4)",
            b,
            None,
            None,
            "",
            || {
                let _ = mapping::trajectory(&s, &t, &a, &l, &x, (&cfg.planner).into());
                Ok(())
            },
        )?;
        rec.add(
            &grp,
            "HPoser decode Z → θp",
            poses,
            None,
            g(e.decoder_mflop_per_pose),
            "",
            || {
                let _ = tpgp.decode(&f);
                Ok(())
            },
        )?;
        let hp = tpgp.decode(&f);
        rec.add(
            &grp,
            "hand layer forward",
            poses,
            None,
            g(e.hand_mflop_per_pose),
            "",
            || {
                let _ = tpgp.hand(&hp)?;
                Ok(())
            },
        )?;
        let hp_leaf = hp.detach().set_requires_grad(true);
        let weights = Tensor::ones([b, frames, nv, 3], (Kind::Float, dev));
        let fused = layer.fused().filter(|_| dev == Device::Cpu);
        rec.add(
            &grp,
            if fused.is_some() {
                "hand layer forward + backward, libtorch"
            } else {
                "hand layer forward + backward"
            },
            poses,
            None,
            g(2.0 * e.hand_mflop_per_pose),
            "backward to the 51 pose values",
            || {
                let v = tpgp.hand(&hp_leaf)?.vertices;
                (v * &weights).sum(Kind::Float).backward();
                let _ = hp_leaf.grad().zero_();
                Ok(())
            },
        )?;
        // What the planner runs where the hand has it (mano::fused): the pass written
        // out on the CPU, its backward after the costs'.
        if let Some(fused) = fused {
            rec.add(
                &grp,
                "hand layer forward + backward",
                poses,
                None,
                g(2.0 * e.hand_mflop_per_pose),
                "the CPU pass (mano::fused), backward to the 51 pose values",
                || {
                    let (v, _, deferred) = fused.pose(&hp_leaf, Kind::Float)?;
                    (v * &weights).sum(Kind::Float).backward();
                    deferred.backward(fused)?;
                    let _ = hp_leaf.grad().zero_();
                    Ok(())
                },
            )?;
        }
        // What the planner's iteration runs on the CPU: the hand pass with the lookup
        // inside it (or, where the hand or field has no such pass, the two apart).
        let dist_weights = Tensor::ones([b, frames, nv], (Kind::Float, dev));
        rec.add(
            &grp,
            "hand layer + grid-SDF lookup, as the planner runs them, forward + backward",
            poses,
            None,
            g(2.0 * (e.hand_mflop_per_pose + e.lookup_mflop_per_pose)),
            "backward to the 51 pose values",
            || {
                let mut pending = Vec::new();
                let (d, _, _) = tpgp.posed_distances(&field, &hp_leaf, Some(&mut pending))?;
                (d * &dist_weights).sum(Kind::Float).backward();
                tpgp.finish_backward(pending)?;
                let _ = hp_leaf.grad().zero_();
                Ok(())
            },
        )?;
        let out = tpgp.hand(&hp)?;
        let pts = out.vertices.reshape([b, -1, 3]);
        rec.add(
            &grp,
            "grid-SDF lookup (all vertices)",
            poses * nv,
            None,
            g(e.lookup_mflop_per_pose),
            "points per call",
            || {
                let _ = field.lookup(&pts)?;
                Ok(())
            },
        )?;
        let leaf = pts.detach().set_requires_grad(true);
        let reference = probs.field_with(0..b as usize, dev, sdf::grid::Backend::Tensor)?;
        for (name, f) in [
            ("grid-SDF lookup forward + backward", &field),
            ("same, libtorch's grid_sampler (reference)", &reference),
        ] {
            rec.add(
                &grp,
                name,
                poses * nv,
                None,
                None,
                "points per call",
                || {
                    f.lookup(&leaf)?.sum(Kind::Float).backward();
                    let _ = leaf.grad().zero_();
                    Ok(())
                },
            )?;
        }
        let d = field.lookup(&pts)?.reshape([b, frames, -1]);
        rec.add(
            &grp,
            "costs C_ptr, C_dir, C_reg → C_traj",
            b,
            None,
            None,
            "",
            || {
                let ptr = costs::penetration(&d);
                let (_, n) = mano::HandLayer::palm(&out.joints);
                let dir = costs::direction(
                    &n,
                    &n.select(1, frames - 1).detach(),
                    cfg.planner.palm_cos_threshold(),
                );
                let _ = costs::trajectory_cost(
                    &ptr,
                    &dir,
                    &costs::regulariser(&a, &l),
                    cfg.planner.gamma,
                );
                Ok(())
            },
        )?;
        // What the planner runs in its first N iterations: C_traj and C_grasp in one pass.
        let r = t.detach().set_requires_grad(true);
        // As the planner runs it: the hand pass's backward, where deferred, after the
        // costs'.
        let pass = |pending: &mut Vec<mano::fused::Deferred>| {
            tpgp.joint_costs(
                &field,
                &s,
                &r,
                &t,
                &a,
                &l,
                true,
                None,
                tpgp_opt::GraspTerms::default(),
                Some(pending),
            )
        };
        let fwd = rec.add(
            &grp,
            "forward, all stages",
            b,
            None,
            None,
            "C_traj + C_grasp",
            || {
                let _ = pass(&mut Vec::new())?;
                Ok(())
            },
        )?;
        let both = rec.add(
            &grp,
            "forward + backward",
            b,
            None,
            Some(e.mflop_per_iteration * b as f64 / 1e3),
            "the whole iteration; FLOPs: its estimate",
            || {
                let mut pending = Vec::new();
                let (c, g) = pass(&mut pending)?;
                let g = g.ok_or_else(|| EvalError::Input("no grasp cost".into()))?;
                (c + g).sum(Kind::Float).backward();
                tpgp.finish_backward(pending)?;
                let _ = al.grad().zero_();
                let _ = r.grad().zero_();
                Ok(())
            },
        )?;
        let e = Entry {
            group: grp.clone(),
            name: "backward (difference)".into(),
            batch: b,
            reps: 0,
            median_s: (both - fwd).max(0.0),
            min_s: (both - fwd).max(0.0),
            per_trajectory_s: None,
            gflop: None,
            note: "forward + backward − forward".into(),
        };
        rec.push(e);
        let grad = Tensor::ones([b, 2 * dim], (Kind::Float, dev));
        let mask = Tensor::ones([b], (Kind::Bool, dev));
        let mut adam = tensors::Adam::new(&al.detach(), cfg.planner.lr);
        let p0 = al.detach();
        rec.add(&grp, "Adam step (masked)", b, None, None, "", || {
            let _ = adam.step(&p0, &grad, &mask);
            Ok(())
        })?;
        let mut refiner = tpgp_opt::TargetRefiner::new(&t, cfg.planner.lr, cfg.jto.steps());
        let mut tracker = tpgp_opt::Tracker::new(b as usize, cfg.planner.early_stop);
        rec.add(
            &grp,
            "JTO as a separate step (as CHOMP + JTO runs it)",
            b,
            None,
            None,
            "",
            || {
                refiner.step(&tpgp, &field, None, &mut tracker, 0)?;
                tracker.active.iter_mut().for_each(|a| *a = true);
                Ok(())
            },
        )?;
    }

    // Whole trajectories: TPGP (the config's early stop, and the paper's 200 iterations)
    // and the baselines, alone and batched.
    let mut fixed = cfg.clone();
    fixed.planner.early_stop = f64::NEG_INFINITY;
    let mut per_traj = std::collections::BTreeMap::<String, (f64, f64)>::new();
    // TPGP's batch of plans, judged below as the evaluation judges them.
    let mut tpgp_batch: Option<Tensor> = None;
    let fixed_kit = PlannerKit::new(
        spec.model,
        &layer,
        &fixed,
        Some(spec.prior),
        Vec::new(),
        dev,
    );
    let tpgp_fixed = fixed_kit.tpgp(Some(spec.prior));
    let chomp = kit.planner(Method::Chomp { jto: false }, cfg.seed)?;
    let cem = kit.planner(Method::Cem, cfg.seed)?;
    let fixed_name = format!("tpgp ({} iterations)", cfg.planner.max_iters);
    // The grasp refiners, each followed by the straight line (whose cost is nil).
    let jto = kit.planner(Method::Refined(crate::Refiner::Jto), cfg.seed)?;
    let learned = crate::Refiner::LEARNED
        .into_iter()
        .filter(|&r| r.network().is_some_and(|n| spec.trained.has(n)))
        .map(|r| Ok((r, kit.planner(Method::Refined(r), cfg.seed)?)))
        .collect::<Result<Vec<_>, EvalError>>()?;
    let names: Vec<String> = learned
        .iter()
        .map(|(r, _)| format!("{} (reimpl.), then linear", Method::Refined(*r).name()))
        .collect();
    let mut settings: Vec<(&str, &dyn TrajectoryPlanner)> = vec![
        ("tpgp", &tpgp),
        (&fixed_name, &tpgp_fixed),
        ("chomp", chomp.as_ref()),
        ("cem", cem.as_ref()),
        ("jto alone, then linear", jto.as_ref()),
    ];
    for ((_, p), name) in learned.iter().zip(&names) {
        settings.push((name, p.as_ref()));
    }
    // GOAL's roll-out, when its network is here.
    let goal = spec
        .trained
        .mnet
        .map(|_| kit.planner(Method::Goal { jto: false }, cfg.seed))
        .transpose()?;
    if let Some(g) = &goal {
        settings.push(("goal (reimpl.)", g.as_ref()));
    }
    // TOCH's denoising and fitting, when its network is here.
    let toch = spec
        .trained
        .toch
        .map(|_| kit.planner(Method::Toch, cfg.seed))
        .transpose()?;
    if let Some(t) = &toch {
        settings.push(("toch (reimpl.)", t.as_ref()));
    }
    for (name, p) in settings {
        {
            // Warm-up, not counted.
            let field = probs.field(0..1, dev)?;
            let (s, t) = probs.rows(0..1);
            p.plan_batch(&field, &s, &t)?;
        }
        let grp = "whole trajectories";
        // B = 1: each of the first `singles` problems alone, the mean of their times.
        let mut one = 0.0;
        let mut iters = 0usize;
        for k in 0..singles {
            let field = probs.field(k..k + 1, dev)?;
            let (s, t) = probs.rows(k..k + 1);
            let plan = p.plan_batch(&field, &s, &t)?;
            one += plan.seconds / singles as f64;
            iters += plan.history.iter().map(Vec::len).max().unwrap_or(0);
        }
        let e = Entry {
            group: grp.into(),
            name: format!("{name}, B = 1"),
            batch: 1,
            reps: singles,
            median_s: one,
            min_s: one,
            per_trajectory_s: Some(one),
            gflop: name
                .starts_with("tpgp")
                .then(|| estimate.mflop_per_iteration * iters as f64 / singles as f64 / 1e3),
            note: format!(
                "mean over {singles} problems, {:.0} iterations each on average",
                iters as f64 / singles as f64
            ),
        };
        rec.push(e);
        let field = probs.field(0..big as usize, dev)?;
        let (s, t) = probs.rows(0..big as usize);
        let plan = p.plan_batch(&field, &s, &t)?;
        if name == "tpgp" {
            tpgp_batch = Some(plan.frames.shallow_clone());
        }
        let it = plan.history.iter().map(Vec::len).max().unwrap_or(0);
        let sum: usize = plan.history.iter().map(Vec::len).sum();
        let e = Entry {
            group: grp.into(),
            name: format!("{name}, B = {big}"),
            batch: big,
            reps: 1,
            median_s: plan.seconds,
            min_s: plan.seconds,
            per_trajectory_s: Some(plan.seconds / big as f64),
            gflop: name
                .starts_with("tpgp")
                .then(|| estimate.mflop_per_iteration * sum as f64 / 1e3),
            note: format!(
                "one batch; {:.0} iterations per sample on average, {it} at most (stopped samples leave the batch)",
                sum as f64 / big as f64
            ),
        };
        rec.push(e);
        per_traj.insert(name.into(), (one, plan.seconds / big as f64));
    }

    // Judging one trajectory: the lift test, SD and TPV, single-threaded.
    let field = probs.field(0..1, dev)?;
    let (s, t) = probs.rows(0..1);
    let plan = tpgp.plan_batch(&field, &s, &t)?;
    let judge = Judge::new(spec.model, cfg)?;
    let posed = judge.pose(&plan.frames)?;
    let j = posed
        .first()
        .ok_or_else(|| EvalError::Input("no trajectory to judge".into()))?;
    let obj = &spec.bench.objects[spec.bench.samples[spec.samples[0]].object];
    let ctx = ObjectContext::new(&obj.mesh, &obj.name, cfg)?;
    ctx.shape()?;
    let grp = "judging one trajectory (single-threaded)";
    let episode = |sim_cfg: &tpgp_config::SimConfig| -> Result<(), EvalError> {
        let _ = judge.lift_with(&ctx, j, sim_cfg)?;
        Ok(())
    };
    let gsr = rec.add(grp, "GSR lift episode", 1, None, None, &obj.name, || {
        episode(&cfg.sim)
    })?;
    // The other hand drive, for comparison (the target applies to the configured one).
    let other = tpgp_config::SimConfig {
        hand: match cfg.sim.hand {
            tpgp_config::HandDrive::Kinematic => tpgp_config::HandDrive::Pd,
            tpgp_config::HandDrive::Pd => tpgp_config::HandDrive::Kinematic,
        },
        ..cfg.sim.clone()
    };
    let label = format!(
        "GSR lift episode, {} hand",
        format!("{:?}", other.hand).to_lowercase()
    );
    rec.add(grp, &label, 1, None, None, &obj.name, || episode(&other))?;
    rec.add(
        grp,
        "SD run (35 steps + hold)",
        1,
        None,
        None,
        &obj.name,
        || {
            let _ = judge.displacement(&ctx, j.last())?;
            Ok(())
        },
    )?;
    rec.add(
        grp,
        "TPV of the trajectory (all frames voxelised)",
        frames,
        None,
        None,
        "",
        || {
            let _ = judge.volumes(&ctx, j)?;
            Ok(())
        },
    )?;

    // Lift episodes as the evaluation runs them: many trajectories in parallel over the
    // rayon threads, each object's collision shapes built once beforehand (not timed).
    // Also with the objects' hulls reduced to `REDUCED_HULL` vertices
    // (`sim.hull_vertices`), the faster, not identical judge, unless the config already
    // reduces them.
    const REDUCED_HULL: usize = 512;
    let lift_rate = match &tpgp_batch {
        Some(frames) => {
            let posed = judge.pose(frames)?;
            let scorer = judge.scorer();
            let mut variants = vec![(cfg.clone(), String::new())];
            if cfg.sim.hull_vertices == 0 {
                let mut reduced = cfg.clone();
                reduced.sim.hull_vertices = REDUCED_HULL;
                variants.push((reduced, format!(", hulls of ≤ {REDUCED_HULL} vertices")));
            }
            let mut rates = Vec::new();
            for (ctx_cfg, label) in &variants {
                let mut ctxs = std::collections::BTreeMap::new();
                for &o in &probs.object_of[..posed.len()] {
                    if let std::collections::btree_map::Entry::Vacant(v) = ctxs.entry(o) {
                        let obj = &spec.bench.objects[o];
                        let c = ObjectContext::new(&obj.mesh, &obj.name, ctx_cfg)?;
                        c.shape()?;
                        v.insert(c);
                    }
                }
                let jobs: Vec<(&ObjectContext, &judge::Posed)> = posed
                    .iter()
                    .zip(&probs.object_of)
                    .map(|(p, o)| (&ctxs[o], p))
                    .collect();
                let clock = Instant::now();
                jobs.par_iter()
                    .map(|(c, p)| scorer.lift(c, p).map(|_| ()))
                    .collect::<Result<Vec<()>, _>>()?;
                let secs = clock.elapsed().as_secs_f64();
                let rate = jobs.len() as f64 / secs.max(1e-12);
                rec.push(Entry {
                    group: "judging many trajectories (parallel)".into(),
                    name: format!(
                        "GSR lift episodes, {} on {} threads{label}",
                        jobs.len(),
                        rayon::current_num_threads()
                    ),
                    batch: jobs.len() as i64,
                    reps: 1,
                    median_s: secs,
                    min_s: secs,
                    per_trajectory_s: Some(secs / jobs.len() as f64),
                    gflop: None,
                    note: format!(
                        "{rate:.1} episodes/s; TPGP's B = {big} plans on {} objects",
                        ctxs.len()
                    ),
                });
                rates.push((rate, label.clone()));
            }
            Some(rates)
        }
        None => None,
    };

    // Peak memory: one plan, one batch at the paper's fixed iterations, and the grasp
    // synthesiser on one object (its candidate batch, optimised and lift-tested).
    let mut memory = Vec::new();
    let one = peak_memory("TPGP, B = 1", || {
        let field = probs.field(0..1, dev)?;
        let (s, t) = probs.rows(0..1);
        tpgp.plan_batch(&field, &s, &t).map(|_| ())?;
        Ok(())
    })?;
    let many = peak_memory(&format!("TPGP, B = {big}, {fixed_name}"), || {
        let field = probs.field(0..big as usize, dev)?;
        let (s, t) = probs.rows(0..big as usize);
        tpgp_fixed.plan_batch(&field, &s, &t).map(|_| ())?;
        Ok(())
    })?;
    let b = &spec.bench.objects[probs.object_of[0]];
    let syn_obj = benchmark::Object {
        name: b.name.clone(),
        source: b.source.clone(),
        family: b.family.clone(),
        split: b.split,
        offset: b.offset,
        mesh: b.mesh.clone(),
    };
    let mut tried = 0;
    let mut synth = peak_memory("grasp synthesis", || {
        let syn = grasp_synth::Synthesiser::new(spec.model, cfg, spec.cache)?;
        tried = syn.object(&syn_obj, cfg.seed, 0)?.candidates;
        Ok(())
    })?;
    if let Some(m) = &mut synth {
        m.name = format!(
            "grasp synthesis of one object ({}, {tried} candidates in {} rounds)",
            syn_obj.name, cfg.synth.rounds
        );
    }
    memory.extend([one, many, synth].into_iter().flatten());

    let rates = vec![first_rate, matmul_rate(dev, spec.budget_s)?];
    let machine = Machine {
        cpu: cpu_name(),
        logical_cores: std::thread::available_parallelism().map_or(1, usize::from),
        torch_threads: tch::get_num_threads(),
        rayon_threads: rayon::current_num_threads(),
        libtorch: libtorch_version(),
        device: format!("{dev:?}"),
        matmul_gflops: rates.iter().copied().fold(0.0, f64::max),
        matmul_gflops_runs: rates,
    };
    let mut checks = checks(
        &per_traj,
        &fixed_name,
        &estimate,
        &machine,
        gsr,
        big,
        &rec.entries,
    );
    for (rate, label) in lift_rate.into_iter().flatten() {
        checks.push(Check {
            what: format!(
                "lift test throughput on {} threads{label}",
                rayon::current_num_threads()
            ),
            measured: format!("{rate:.1} episodes/s"),
            target: "≥ 30 episodes/s on two threads".into(),
            met: Some(rate >= 30.0),
        });
    }
    if let Some(m) = memory
        .iter()
        .find(|m| m.name.starts_with("TPGP, B = ") && !m.name.starts_with("TPGP, B = 1"))
    {
        checks.push(Check {
            what: format!("peak resident memory, {}", m.name),
            measured: format!(
                "{:.2} GB (the process before it: {:.2} GB)",
                m.peak_bytes as f64 / 1e9,
                m.baseline_bytes as f64 / 1e9
            ),
            target: "< 4 GB".into(),
            met: Some(m.peak_bytes < 4_000_000_000),
        });
    }
    Ok(Report {
        machine,
        entries: rec.entries,
        estimate,
        memory,
        checks,
    })
}

fn checks(
    per_traj: &std::collections::BTreeMap<String, (f64, f64)>,
    fixed_name: &str,
    est: &Estimate,
    m: &Machine,
    gsr: f64,
    big: i64,
    entries: &[Entry],
) -> Vec<Check> {
    let mut out = Vec::new();
    if let Some(&(one, many)) = per_traj.get("tpgp") {
        out.push(Check {
            what: "TPGP per trajectory, B = 1".into(),
            measured: format!("{one:.3} s"),
            target: "< 1 s".into(),
            met: Some(one < 1.0),
        });
        // Batching compared like for like: with early stop the B = 1 problems (the first
        // few) and the batch (many more) stop after different numbers of iterations, so
        // the ratio is taken where every sample runs the same fixed count.
        if let Some(&(one_f, many_f)) = per_traj.get(fixed_name) {
            out.push(Check {
                what: format!("TPGP amortised per trajectory, B = {big}, {fixed_name}"),
                measured: format!(
                    "{many_f:.3} s ({:.2}× the B = 1 time, {one_f:.3} s)",
                    many_f / one_f
                ),
                target: "≤ 0.5 × the B = 1 time".into(),
                met: Some(many_f <= 0.5 * one_f),
            });
        }
        let it = entries
            .iter()
            .find(|e| e.name == format!("tpgp, B = {big}"))
            .and_then(|e| e.gflop)
            .unwrap_or(0.0);
        let bound = it / big as f64 / m.matmul_gflops;
        out.push(Check {
            what: format!("TPGP amortised vs the FLOP bound at B = {big}"),
            measured: format!(
                "{many:.3} s vs {bound:.3} s ({:.1}×; {:.0} MFLOP per iteration and sample at {:.0} GFLOP/s)",
                many / bound.max(1e-12),
                est.mflop_per_iteration,
                m.matmul_gflops
            ),
            target: "within 3×".into(),
            met: Some(many <= 3.0 * bound),
        });
        // Where the time goes at the large batch, for the report's "why".
        let grp = format!("TPGP iteration stages, B = {big} (");
        let stage = |name: &str| {
            entries
                .iter()
                .find(|e| e.group.starts_with(&grp) && e.name == name)
                .map_or(0.0, |e| e.median_s)
        };
        let total =
            stage("forward + backward") + stage("JTO step (C_grasp forward + backward + Adam)");
        if total > 0.0 {
            let parts = [
                ("HPoser decode", stage("HPoser decode Z → θp")),
                (
                    "hand layer + grid-SDF lookup as the planner runs them",
                    stage(
                        "hand layer + grid-SDF lookup, as the planner runs them, forward + backward",
                    ),
                ),
            ];
            let text: Vec<String> = parts
                .iter()
                .map(|(n, t)| format!("{n} {:.0} %", 100.0 * t / total))
                .collect();
            out.push(Check {
                what: format!("where an iteration's time goes at B = {big}"),
                measured: format!("{} of {:.0} ms", text.join(", "), total * 1e3),
                target: "–".into(),
                met: None,
            });
        }
    }
    out.push(Check {
        what: "one GSR lift episode".into(),
        measured: format!("{gsr:.3} s"),
        target: "< 0.5 s".into(),
        met: Some(gsr < 0.5),
    });
    out
}

impl Report {
    /// The report as Markdown: machine, every entry, the estimate and the checks.
    pub fn markdown(&self) -> String {
        let m = &self.machine;
        let mut s = String::from("# tpgp bench\n\n");
        s += &format!(
            "Machine: {} ({} logical cores), libtorch {}, device {}, {} torch threads, {} rayon threads; matmul rate {:.0} GFLOP/s (f32, 1024³; the best of {} measured at the run's start and end, the FLOP bounds' divisor).\n\n",
            m.cpu,
            m.logical_cores,
            m.libtorch,
            m.device,
            m.torch_threads,
            m.rayon_threads,
            m.matmul_gflops,
            m.matmul_gflops_runs
                .iter()
                .map(|r| format!("{r:.0}"))
                .collect::<Vec<_>>()
                .join(" and ")
        );
        let mut group = "";
        for e in &self.entries {
            if e.group != group {
                group = &e.group;
                s += &format!(
                    "\n## {group}\n\n| item | batch | reps | median | per trajectory | GFLOP | GFLOP/s | note |\n|---|---:|---:|---:|---:|---:|---:|---|\n"
                );
            }
            let per = e.per_trajectory_s.map_or("".into(), fmt_s);
            let (gf, rate) = match e.gflop {
                Some(g) => (
                    format!("{g:.3}"),
                    format!("{:.1}", g / e.median_s.max(1e-12)),
                ),
                None => (String::new(), String::new()),
            };
            s += &format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
                e.name,
                e.batch,
                e.reps,
                fmt_s(e.median_s),
                per,
                gf,
                rate,
                e.note
            );
        }
        let e = &self.estimate;
        s += &format!(
            "\n## FLOP estimate per TPGP iteration\n\nT + 1 = {} frames, V = {}, H = {}, dz = {}: decoder {:.2}, hand {:.2}, lookup {:.3} MFLOP per pose → {:.1} MFLOP per iteration and sample; ≈ {:.1} MB of intermediates per iteration and sample. {}. At the measured {:.0} GFLOP/s one iteration of one sample is bounded below by {}.\n",
            e.frames,
            e.vertices,
            e.hidden,
            e.dim_z,
            e.decoder_mflop_per_pose,
            e.hand_mflop_per_pose,
            e.lookup_mflop_per_pose,
            e.mflop_per_iteration,
            e.mbytes_per_iteration,
            e.formula,
            m.matmul_gflops,
            fmt_s(e.mflop_per_iteration / 1e3 / m.matmul_gflops)
        );
        if !self.memory.is_empty() {
            s += "\n## Peak resident memory\n\nThe process's peak while each configuration ran, its heap's free memory returned and the peak reset just before (`/proc/self/status` VmHWM); the process before it (libtorch, the benchmark, grids, the prior) is included.\n\n| configuration | peak | the process before it |\n|---|---:|---:|\n";
            for m in &self.memory {
                s += &format!(
                    "| {} | {:.0} MB | {:.0} MB |\n",
                    m.name,
                    m.peak_bytes as f64 / 1e6,
                    m.baseline_bytes as f64 / 1e6
                );
            }
        }
        s += &format!(
            "\n## Targets\n\nThe paper, for reference (RTX 3090, their code): TPGP {PAPER_TPGP_S} s, CHOMP {PAPER_CHOMP_S} s per trajectory.\n\n| target | measured | wanted | met |\n|---|---|---|---|\n"
        );
        for c in &self.checks {
            s += &format!(
                "| {} | {} | {} | {} |\n",
                c.what,
                c.measured,
                c.target,
                match c.met {
                    Some(true) => "yes",
                    Some(false) => "no",
                    None => "–",
                }
            );
        }
        s
    }
}

fn fmt_s(t: f64) -> String {
    if t >= 1.0 {
        format!("{t:.2} s")
    } else if t >= 1e-3 {
        format!("{:.2} ms", t * 1e3)
    } else {
        format!("{:.1} µs", t * 1e6)
    }
}
