//! RefineNet's training, checkpoints and use as a refiner.
//!
//! The training pairs are the train split's ground-truth grasps, each perturbed afresh
//! every epoch with the benchmark's own noise model (`[data]`: what the test targets
//! are made with); GrabNet's losses compare the refined hand with the ground truth's
//! (per-vertex |signed distance| to the object, the vertices, the mesh's edge vectors),
//! weighted per vertex by how often the train grasps touch the object there (ours:
//! GrabNet's weights are a file made for MANO's 778 vertices). Validation: the
//! validation objects' grasps under one fixed perturbation, the refined hand's mean
//! vertex error against the ground truth (mm), beside the unrefined input's.
//!
//! A checkpoint is `refinenet.safetensors` (the variables, Adam's moments, the per-epoch
//! losses) and `refinenet.json`, both written atomically after every epoch, the weights
//! first. Every random draw of epoch e — the order, the perturbations, dropout — comes
//! from the seed and e, so a resumed run ends with the same weights as an uninterrupted
//! one. libtorch's generator is global: one training per process.

use std::path::{Path, PathBuf};
use std::time::Instant;

use mano::HandLayer;
use sdf::GridSdf;
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};
use tpgp_config::{DataConfig, RefinenetConfig};
use tpgp_opt::refine::{check_targets, keep_failed};
use tpgp_opt::{GraspRefiner, PlanError, Refined, Status};
use util::SplitMix;

use crate::RefinerError;
use crate::refinenet::{self, RefineNet};

pub const WEIGHTS: &str = "refinenet.safetensors";
pub const SIDECAR: &str = "refinenet.json";
/// The per-epoch losses in the weights file, `[epochs done, 3]` f64: epoch, training
/// loss, validation vertex error (mm).
const STATS: &str = "checkpoint.stats";
/// A vertex within this distance of the object's surface touches it (metres).
const CONTACT: f64 = 0.005;
/// The contact weights run from 1 (never touching) to 1 + this (touching most often).
const CONTACT_GAIN: f64 = 9.0;
/// GrabNet's distance loss weighs vertices by the contact weights to this power.
const DISTANCE_WEIGHT_POWER: f64 = 1.0 / 2.5;

/// Ground-truth grasps on objects: `object[i]` is the row of the training field.
#[derive(Debug, Clone, Default)]
pub struct Grasps {
    pub gt: Vec<[f64; 51]>,
    pub object: Vec<usize>,
}

/// What RefineNet trains and validates on.
pub struct TrainData<'a> {
    /// One row per object (`Grasps::object` indexes it).
    pub field: &'a GridSdf,
    pub train: Grasps,
    /// The validation objects' grasps (may be empty: then no validation error).
    pub val: Grasps,
    /// The perturbation's noise model.
    pub noise: &'a DataConfig,
    /// One line saying what the data are (recorded in the sidecar).
    pub data: String,
}

/// Losses of one epoch (`val_vertex_mm`: the refined validation grasps' mean vertex
/// error against the ground truth, mm).
pub use hposer::train::EpochStats;

/// The checkpoint's sidecar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    pub format: String,
    pub hand_model: String,
    pub vertices: i64,
    pub seed: u64,
    pub data: String,
    /// FNV-1a of the training and validation grasps, their objects' fields and the
    /// noise model: a resumed run must train on the same data.
    pub data_fnv: String,
    pub epochs_done: usize,
    pub epochs_planned: usize,
    /// The unrefined validation inputs' mean vertex error, mm (what refining improves on).
    pub val_input_vertex_mm: f64,
    pub stats: Vec<EpochStats>,
    pub config: RefinenetConfig,
}

impl Sidecar {
    pub fn is_complete(&self) -> bool {
        self.epochs_done >= self.epochs_planned
    }
}

/// What to train and where to keep the checkpoint.
pub struct TrainSpec<'a> {
    pub cfg: &'a RefinenetConfig,
    pub seed: u64,
    pub data: &'a TrainData<'a>,
    pub hand_model: String,
    pub out_dir: PathBuf,
    /// Stop after this many epochs in this call (None: all); for interruption tests.
    pub stop_after: Option<usize>,
}

/// GrabNet's three losses (each already weighted) of refined vertices `v` against the
/// ground truth's `v_gt` (`[B, V, 3]`), with their signed distances `d`, `d_gt`
/// (`[B, V]`), per-vertex weights `w` (`[V]`) and mesh edges `[E, 2]`:
/// distance = wd · mean(| |d| − |d_gt| | · w^0.4), vertex = wv · mean(|v − v_gt| · w),
/// edge = we · mean(|(v_a − v_b) − (v_gt,a − v_gt,b)|).
pub fn losses(
    v: &Tensor,
    v_gt: &Tensor,
    d: &Tensor,
    d_gt: &Tensor,
    w: &Tensor,
    edges: &Tensor,
    cfg: &RefinenetConfig,
) -> [Tensor; 3] {
    let kind = v.kind();
    let dist = ((d.abs() - d_gt.abs()).abs() * w.pow_tensor_scalar(DISTANCE_WEIGHT_POWER))
        .mean(kind)
        * cfg.distance_weight;
    let vert = ((v - v_gt).abs() * w.view([1, -1, 1])).mean(kind) * cfg.vertex_weight;
    let (a, b) = (edges.select(1, 0), edges.select(1, 1));
    let e = |x: &Tensor| x.index_select(1, &a) - x.index_select(1, &b);
    let edge = (e(v) - e(v_gt)).abs().mean(kind) * cfg.edge_weight;
    [dist, vert, edge]
}

/// Hand vertices `[B, V, 3]` of hand parameters `[B, 51]`.
fn hand_vertices(layer: &HandLayer, pose: &Tensor) -> Result<Tensor, RefinerError> {
    let p = pose.to_kind(layer.kind()).to_device(layer.device());
    Ok(layer.forward_pose(&p)?.vertices)
}

/// How often each vertex of the train grasps touches the object → weights `[V]` in
/// [1, 1 + [`CONTACT_GAIN`]].
fn contact_weights(layer: &HandLayer, data: &TrainData<'_>) -> Result<Tensor, RefinerError> {
    let _g = tch::no_grad_guard();
    let n = data.train.gt.len();
    let mut count = Tensor::zeros([layer.num_vertices()], (Kind::Double, Device::Cpu));
    for chunk in (0..n).collect::<Vec<_>>().chunks(256) {
        let rows: Vec<i64> = chunk.iter().map(|&i| data.train.object[i] as i64).collect();
        let f = data.field.select_rows(&rows)?;
        let v = hand_vertices(layer, &poses(&data.train.gt, chunk))?;
        let d = f.lookup(&v)?;
        count += d
            .abs()
            .le(CONTACT)
            .to_kind(Kind::Double)
            .sum_dim_intlist(&[0i64][..], false, Kind::Double)
            .to_device(Device::Cpu);
    }
    let max = f64::try_from(count.max())?.max(1.0);
    Ok((count * (CONTACT_GAIN / max) + 1.0)
        .to_kind(layer.kind())
        .to_device(layer.device()))
}

/// `[n, 51]` f64 of the chosen rows.
fn poses(all: &[[f64; 51]], rows: &[usize]) -> Tensor {
    let flat: Vec<f64> = rows.iter().flat_map(|&i| all[i]).collect();
    Tensor::from_slice(&flat).view([rows.len() as i64, 51])
}

/// Perturbed copies of grasps `rows` for `epoch`, the `copy`-th of each: every draw
/// seeded by (seed, epoch, grasp, copy).
fn perturbed(
    g: &Grasps,
    rows: &[usize],
    copy: &[usize],
    noise: &DataConfig,
    seed: u64,
    epoch: u64,
) -> Tensor {
    let flat: Vec<f64> = rows
        .iter()
        .zip(copy)
        .flat_map(|(&i, &c)| {
            let mut rng = SplitMix(
                seed ^ epoch.wrapping_mul(0xA076_1D64_78BD_642F)
                    ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    ^ (c as u64).wrapping_mul(0xE703_7ED1_A0B4_28DB),
            );
            benchmark::motion::noisy(&g.gt[i], noise, &mut rng)
        })
        .collect();
    Tensor::from_slice(&flat).view([rows.len() as i64, 51])
}

/// Mean vertex error (mm) of `net`'s refinement of perturbed `g` (a fixed draw) and of
/// the unrefined inputs.
fn validation_mm(
    net: &RefineNet,
    layer: &HandLayer,
    data: &TrainData<'_>,
    seed: u64,
) -> Result<(f64, f64), RefinerError> {
    let _g = tch::no_grad_guard();
    let n = data.val.gt.len();
    if n == 0 {
        return Ok((f64::NAN, f64::NAN));
    }
    let (mut refined, mut input) = (0.0, 0.0);
    for chunk in (0..n).collect::<Vec<_>>().chunks(256) {
        let rows: Vec<i64> = chunk.iter().map(|&i| data.val.object[i] as i64).collect();
        let f = data.field.select_rows(&rows)?;
        let p = perturbed(
            &data.val,
            chunk,
            &vec![0; chunk.len()],
            data.noise,
            seed,
            u64::MAX,
        );
        let v_gt = hand_vertices(layer, &poses(&data.val.gt, chunk))?;
        let out = net.forward(layer, &f, &p, false)?;
        let err = |v: &Tensor| -> Result<f64, RefinerError> {
            let e = (v - &v_gt)
                .square()
                .sum_dim_intlist(&[-1i64][..], false, Kind::Double)
                .sqrt()
                .mean_dim(&[1i64][..], false, Kind::Double)
                .sum(Kind::Double);
            Ok(f64::try_from(e)?)
        };
        refined += err(&out.vertices)?;
        input += err(&hand_vertices(layer, &p)?)?;
    }
    Ok((refined / n as f64 * 1000.0, input / n as f64 * 1000.0))
}

fn data_fnv(data: &TrainData<'_>) -> String {
    let mut f = util::Fnv::new();
    for g in [&data.train, &data.val] {
        f.f64s(g.gt.as_flattened());
        f.u32s(&g.object.iter().map(|&o| o as u32).collect::<Vec<_>>());
    }
    for c in data.field.box_centres() {
        f.f64s(&c);
    }
    f.f64s(&[
        data.noise.noise_transl,
        data.noise.noise_global_orient,
        data.noise.noise_hand_pose,
    ]);
    f.hex()
}

/// Epochs a training runs: the config's, or more so that it makes at least
/// `min_steps` optimiser steps over `n` training grasps (`perturbations` copies each).
pub fn planned_epochs(cfg: &RefinenetConfig, n: usize) -> usize {
    let batches = (n * cfg.perturbations / cfg.batch_size.max(1)).max(1);
    cfg.epochs.max(cfg.min_steps.div_ceil(batches))
}

fn checkpoint_err(path: &Path, message: impl Into<String>) -> RefinerError {
    RefinerError::Checkpoint {
        path: path.to_owned(),
        message: message.into(),
    }
}

fn write_sidecar(dir: &Path, side: &Sidecar) -> Result<(), RefinerError> {
    let text =
        serde_json::to_string_pretty(side).map_err(|e| RefinerError::Input(e.to_string()))?;
    util::atomic::write_bytes(&dir.join(SIDECAR), text.as_bytes())
        .map_err(|e| checkpoint_err(&e.path, e.message))
}

/// Reads a checkpoint's sidecar.
pub fn read_sidecar(dir: &Path) -> Result<Sidecar, RefinerError> {
    let p = dir.join(SIDECAR);
    let text = std::fs::read_to_string(&p).map_err(|e| checkpoint_err(&p, e.to_string()))?;
    let side: Sidecar =
        serde_json::from_str(&text).map_err(|e| checkpoint_err(&p, e.to_string()))?;
    if side.format != "tpgp-refinenet" {
        return Err(checkpoint_err(
            &p,
            format!("format `{}`, not `tpgp-refinenet`", side.format),
        ));
    }
    Ok(side)
}

/// Loads a trained RefineNet for `layer`'s hand (named `hand_model`), frozen.
pub fn load(
    dir: &Path,
    layer: &HandLayer,
    hand_model: &str,
) -> Result<(RefineNet, Sidecar), RefinerError> {
    let side = read_sidecar(dir)?;
    let p = dir.join(SIDECAR);
    if side.hand_model != hand_model || side.vertices != layer.num_vertices() {
        return Err(checkpoint_err(
            &p,
            format!(
                "was trained for hand `{}` ({} vertices), not `{hand_model}` ({})",
                side.hand_model,
                side.vertices,
                layer.num_vertices()
            ),
        ));
    }
    if !side.is_complete() {
        return Err(checkpoint_err(
            &p,
            format!(
                "training stopped after {} of {} epochs; resume it with the same command",
                side.epochs_done, side.epochs_planned
            ),
        ));
    }
    let mut net = RefineNet::new(&side.config, side.vertices, layer.device());
    tensors::checkpoint::restore_weights(&dir.join(WEIGHTS), &net.named_tensors())?;
    net.vs.freeze();
    Ok((net, side))
}

/// Trains (or resumes) a RefineNet into `spec.out_dir`; `progress(epoch, batch, batches,
/// loss)` after every batch. Returns the model and the sidecar written last.
pub fn train(
    spec: &TrainSpec<'_>,
    layer: &HandLayer,
    mut progress: impl FnMut(usize, usize, usize, f64),
) -> Result<(RefineNet, Sidecar), RefinerError> {
    let cfg = spec.cfg;
    let data = spec.data;
    let n = data.train.gt.len();
    if n < 2 || data.train.object.len() != n || data.val.object.len() != data.val.gt.len() {
        return Err(RefinerError::Input(format!(
            "RefineNet needs at least 2 training grasps, each with its object; got {n} grasps and {} objects",
            data.train.object.len()
        )));
    }
    let rows = data.field.batch() as usize;
    for g in [&data.train, &data.val] {
        if let Some(bad) = g.object.iter().find(|&&o| o >= rows) {
            return Err(RefinerError::Input(format!(
                "a grasp's object {bad} is not among the field's {rows} rows"
            )));
        }
        if g.gt.iter().flatten().any(|x| !x.is_finite()) {
            return Err(RefinerError::Input(
                "a ground-truth grasp is not finite".into(),
            ));
        }
    }
    std::fs::create_dir_all(&spec.out_dir)
        .map_err(|e| checkpoint_err(&spec.out_dir, e.to_string()))?;
    let _lock =
        util::lock::Lock::acquire(&spec.out_dir).map_err(|e| checkpoint_err(&e.path, e.message))?;
    let device = layer.device();
    tch::manual_seed(spec.seed as i64 ^ 0x5eed_4ef1);
    let net = RefineNet::new(cfg, layer.num_vertices(), device);
    let (vars, mut adams) = tensors::trainable(net.named_tensors(), cfg.lr);
    let (_, input_mm) = validation_mm(&net, layer, data, spec.seed)?;
    let mut side = Sidecar {
        format: "tpgp-refinenet".into(),
        hand_model: spec.hand_model.clone(),
        vertices: layer.num_vertices(),
        seed: spec.seed,
        data: data.data.clone(),
        data_fnv: data_fnv(data),
        epochs_done: 0,
        epochs_planned: planned_epochs(cfg, n),
        val_input_vertex_mm: input_mm,
        stats: Vec::new(),
        config: cfg.clone(),
    };
    let weights = spec.out_dir.join(WEIGHTS);
    if spec.out_dir.join(SIDECAR).is_file() {
        let prev = read_sidecar(&spec.out_dir)?;
        let sp = spec.out_dir.join(SIDECAR);
        if prev.config != side.config
            || prev.seed != side.seed
            || prev.hand_model != side.hand_model
            || prev.data_fnv != side.data_fnv
        {
            return Err(checkpoint_err(
                &sp,
                format!(
                    "holds a RefineNet of another config, seed, hand or data ({}); this run's is {}: use another --out",
                    prev.data, side.data
                ),
            ));
        }
        tensors::checkpoint::restore_weights(&weights, &net.named_tensors())?;
        let rows = tensors::checkpoint::restore_state(&weights, &mut adams, STATS, 3)?;
        let stats: Vec<EpochStats> = rows.iter().map(|r| EpochStats::from_row(r)).collect();
        if stats.len() < prev.stats.len() || stats[..prev.stats.len()] != prev.stats[..] {
            return Err(checkpoint_err(
                &weights,
                format!(
                    "records {} epochs, {SIDECAR} {}, with other losses: not one run's files; use another --out",
                    stats.len(),
                    prev.stats.len()
                ),
            ));
        }
        side.epochs_done = stats.len();
        side.stats = stats;
        if side.epochs_done > prev.epochs_done {
            write_sidecar(&spec.out_dir, &side)?;
        }
    }
    let w = contact_weights(layer, data)?;
    let edges = refinenet::edges(layer.faces())?.to_device(device);
    let bs = cfg.batch_size;
    let pairs = n * cfg.perturbations;
    let batches = (pairs / bs).max(1);
    for (ran, epoch) in (side.epochs_done..side.epochs_planned).enumerate() {
        if spec.stop_after.is_some_and(|s| ran >= s) {
            break;
        }
        tch::manual_seed(
            (spec.seed as i64)
                .wrapping_mul(1_000_003)
                .wrapping_add(epoch as i64),
        );
        // Pair j is copy j / n of grasp j % n.
        let mut order: Vec<usize> = (0..pairs).collect();
        let mut rng = SplitMix(spec.seed ^ (epoch as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03));
        for i in (1..pairs).rev() {
            let j = (rng.next_u64() % (i as u64 + 1)) as usize;
            order.swap(i, j);
        }
        let mut sum = 0.0;
        for b in 0..batches {
            let picked = &order[b * bs..((b + 1) * bs).min(pairs)];
            let chunk: Vec<usize> = picked.iter().map(|j| j % n).collect();
            let copy: Vec<usize> = picked.iter().map(|j| j / n).collect();
            let chunk = chunk.as_slice();
            let rows: Vec<i64> = chunk.iter().map(|&i| data.train.object[i] as i64).collect();
            let f = data.field.select_rows(&rows)?;
            let input = perturbed(
                &data.train,
                chunk,
                &copy,
                data.noise,
                spec.seed,
                epoch as u64,
            );
            let (v_gt, d_gt) = tch::no_grad(|| -> Result<_, RefinerError> {
                let v = hand_vertices(layer, &poses(&data.train.gt, chunk))?;
                let d = f.lookup(&v)?;
                Ok((v, d))
            })?;
            let out = net.forward(layer, &f, &input, true)?;
            let d = f.lookup(&out.vertices)?;
            let [l1, l2, l3] = losses(&out.vertices, &v_gt, &d, &d_gt, &w, &edges, cfg);
            let lv = tensors::descend(&vars, &mut adams, &(l1 + l2 + l3), cfg.weight_decay)?;
            if !lv.is_finite() {
                return Err(RefinerError::Input(format!(
                    "the loss became {lv} at epoch {epoch}, batch {b}: training diverged (lower refinenet.lr)"
                )));
            }
            sum += lv;
            progress(epoch, b, batches, lv);
        }
        let (val_mm, _) = validation_mm(&net, layer, data, spec.seed)?;
        side.stats.push(EpochStats {
            epoch,
            train_loss: sum / batches as f64,
            val_vertex_mm: val_mm,
        });
        side.epochs_done = epoch + 1;
        let rows: Vec<Vec<f64>> = side.stats.iter().map(EpochStats::row).collect();
        tensors::checkpoint::save(&weights, &net.named_tensors(), &adams, STATS, &rows)?;
        write_sidecar(&spec.out_dir, &side)?;
    }
    Ok((net, side))
}

/// A trained RefineNet as a [`GraspRefiner`]: its `iters` refinements in eval mode.
pub struct Refiner<'a> {
    pub net: &'a RefineNet,
    pub layer: &'a HandLayer,
}

impl GraspRefiner for Refiner<'_> {
    fn refine(&self, field: &GridSdf, target: &Tensor) -> Result<Refined, PlanError> {
        let b = check_targets(field, target)? as usize;
        let clock = Instant::now();
        let out = tch::no_grad(|| self.net.forward(self.layer, field, target, false))?;
        let pose = refinenet::to_pose(&out.rot6d, &out.transl)?
            .to_kind(target.kind())
            .to_device(target.device());
        let mut status = vec![Status::MaxIterations; b];
        let target = keep_failed(target, &pose, &mut status);
        Ok(Refined {
            target,
            status,
            seconds: clock.elapsed().as_secs_f64(),
        })
    }
}
