//! The learned refiners' training, checkpoints and, for RefineNet, its use as a refiner.
//!
//! [`fit`] trains any [`Learner`] (RefineNet here, ContactNet in [`crate::grasptta`]) on
//! perturbed ground-truth grasps with the same data, schedule, checkpoint and resume
//! rules; each learner brings its network, loss and validation error.
//!
//! RefineNet's training pairs are the train split's ground-truth grasps, each perturbed afresh
//! every epoch with the benchmark's own noise model (`[data]`: what the test targets
//! are made with); GrabNet's losses compare the refined hand with the ground truth's
//! (per-vertex |signed distance| to the object, the vertices, the mesh's edge vectors),
//! weighted per vertex by how often the train grasps touch the object there (ours:
//! GrabNet's weights are a file made for MANO's 778 vertices). Validation: the
//! validation objects' grasps under one fixed perturbation, the refined hand's mean
//! vertex error against the ground truth (mm), beside the unrefined input's.
//!
//! A checkpoint is `<name>.safetensors` (the variables, Adam's moments, the per-epoch
//! losses) and `<name>.json`, both written atomically after every epoch, the weights
//! first. Every random draw of epoch e — the order, the perturbations, dropout — comes
//! from the seed and e, so a resumed run ends with the same weights as an uninterrupted
//! one. libtorch's generator is global: while a training runs nothing else in the
//! process may draw from it — another training, or creating a network (its initial
//! weights).

use std::path::{Path, PathBuf};
use std::time::Instant;

use mano::HandLayer;
use sdf::GridSdf;
use serde::de::DeserializeOwned;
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
/// loss, validation error.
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
    /// Each grasp's ground-truth approach, from its start to the grasp (what a motion
    /// learner trains on); empty when the data have none.
    pub approach: Vec<Vec<[f64; 51]>>,
}

/// What a refiner trains and validates on.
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

/// Losses of one epoch: the training loss and the validation error (what it measures:
/// the sidecar's `val_metric`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    pub epoch: usize,
    pub train_loss: f64,
    /// Read from `val_vertex_mm` too: RefineNet's sidecars named it so.
    #[serde(alias = "val_vertex_mm")]
    pub val_error: f64,
}

impl EpochStats {
    fn from_row(r: &[f64]) -> Self {
        Self {
            epoch: r[0] as usize,
            train_loss: r[1],
            val_error: r[2],
        }
    }

    fn row(&self) -> Vec<f64> {
        vec![self.epoch as f64, self.train_loss, self.val_error]
    }
}

fn vertex_mm() -> String {
    RefineNet::VAL_METRIC.into()
}

/// A checkpoint's sidecar (`C`: the learner's config section).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar<C = RefinenetConfig> {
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
    /// What `val_error` and `val_input_error` measure.
    #[serde(default = "vertex_mm")]
    pub val_metric: String,
    /// The unrefined validation inputs' error (what the learner improves on).
    #[serde(alias = "val_input_vertex_mm")]
    pub val_input_error: f64,
    pub stats: Vec<EpochStats>,
    pub config: C,
}

impl<C> Sidecar<C> {
    pub fn is_complete(&self) -> bool {
        self.epochs_done >= self.epochs_planned
    }
}

/// What to train and where to keep the checkpoint.
pub struct TrainSpec<'a, C = RefinenetConfig> {
    pub cfg: &'a C,
    pub seed: u64,
    pub data: &'a TrainData<'a>,
    pub hand_model: String,
    pub out_dir: PathBuf,
    /// Stop after this many epochs in this call (None: all); for interruption tests.
    pub stop_after: Option<usize>,
}

/// How a learner is optimised: Adam's rate and coupled L2 decay, the batch, the
/// perturbed copies of each grasp per epoch, and the epochs (at least `min_steps`
/// optimiser steps).
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    pub lr: f64,
    pub weight_decay: f64,
    pub batch_size: usize,
    pub perturbations: usize,
    pub epochs: usize,
    pub min_steps: usize,
}

impl Schedule {
    /// Epochs a training runs: the config's, or more so that it makes at least
    /// `min_steps` optimiser steps over `n` training grasps.
    pub fn planned_epochs(&self, n: usize) -> usize {
        self.epochs.max(self.min_steps.div_ceil(self.batches(n)))
    }

    /// Optimiser steps an epoch makes over `n` training grasps: the full batches of
    /// their `perturbations` copies (at least one).
    pub fn batches(&self, n: usize) -> usize {
        (n * self.perturbations / self.batch_size.max(1)).max(1)
    }

    /// Optimiser steps a whole training over `n` training grasps makes.
    pub fn planned_steps(&self, n: usize) -> usize {
        self.planned_epochs(n) * self.batches(n)
    }
}

/// The [`Schedule`] of a config section with fields of its names (every learner's,
/// here and in other crates).
#[macro_export]
macro_rules! schedule_of {
    ($c:expr) => {
        $crate::train::Schedule {
            lr: $c.lr,
            weight_decay: $c.weight_decay,
            batch_size: $c.batch_size,
            perturbations: $c.perturbations,
            epochs: $c.epochs,
            min_steps: $c.min_steps,
        }
    };
}
pub use schedule_of;

/// [`tpgp_config::Config::validate`] of the default config with one section set by
/// `set`: how a [`Learner`] checks the section its sidecar holds.
pub fn check_section(set: impl FnOnce(&mut tpgp_config::Config)) -> Result<(), (String, String)> {
    let mut c = tpgp_config::Config::default();
    set(&mut c);
    c.validate()
}

/// A network [`fit`] trains on perturbed ground-truth grasps.
pub trait Learner: Sized {
    /// Its config section.
    type Config: Clone + PartialEq + Serialize + DeserializeOwned;
    /// What it computes once per training from the data (weights, point sets).
    type Aux;
    /// Its name in messages ("RefineNet").
    const NAME: &'static str;
    /// The sidecar's `format`.
    const FORMAT: &'static str;
    const WEIGHTS: &'static str;
    const SIDECAR: &'static str;
    /// What the validation error measures.
    const VAL_METRIC: &'static str;
    /// Whether it trains on the grasps' approaches (a motion learner), which the data
    /// must then hold.
    const USES_APPROACHES: bool = false;

    fn schedule(cfg: &Self::Config) -> Schedule;
    /// Checks the section as a config file's would be ([`tpgp_config::Config::validate`]):
    /// a damaged sidecar must not build a network of absurd size. The error is (key,
    /// what is wrong with it).
    fn check_config(cfg: &Self::Config) -> Result<(), (String, String)>;
    /// Whether two configs train the same network (a resumed run must): by default
    /// equality; a section that also holds settings of the network's use overrides it.
    fn same_training(a: &Self::Config, b: &Self::Config) -> bool {
        a == b
    }
    /// Fresh weights for `layer`'s hand (from tch's generator: seeded by the caller).
    fn create(cfg: &Self::Config, layer: &HandLayer) -> Self;
    /// The network's variables (weights and BatchNorm statistics).
    fn var_store(&self) -> &tch::nn::VarStore;
    fn var_store_mut(&mut self) -> &mut tch::nn::VarStore;
    /// Every variable with its name, sorted.
    fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut v: Vec<(String, Tensor)> = self.var_store().variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }
    fn freeze(&mut self) {
        self.var_store_mut().freeze();
    }
    fn aux(&self, layer: &HandLayer, data: &TrainData<'_>) -> Result<Self::Aux, RefinerError>;
    /// The training loss of perturbed `input` (`[b, 51]`) of ground truths `gt`
    /// (`[b, 51]`) on `field`'s rows `rows` (`f` holds them).
    fn loss(&self, aux: &Self::Aux, batch: &Batch<'_>) -> Result<Tensor, RefinerError>;
    /// The validation error summed over a batch (eval mode), and the unrefined
    /// input's.
    fn val_error(&self, aux: &Self::Aux, batch: &Batch<'_>) -> Result<(f64, f64), RefinerError>;
}

/// One batch of (perturbed input, ground truth) pairs on their objects.
pub struct Batch<'a> {
    pub layer: &'a HandLayer,
    /// The pairs' grasps: their indices into `split` (for what else it holds of them,
    /// their approaches).
    pub items: &'a [usize],
    pub split: &'a Grasps,
    /// The objects' rows of the training field, one per pair.
    pub rows: &'a [i64],
    /// Those rows of the training field.
    pub field: &'a GridSdf,
    pub input: &'a Tensor,
    pub gt: &'a Tensor,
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
pub fn hand_vertices(layer: &HandLayer, pose: &Tensor) -> Result<Tensor, RefinerError> {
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
pub(crate) fn poses(all: &[[f64; 51]], rows: &[usize]) -> Tensor {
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

/// `L`'s mean validation error on the validation grasps under one fixed perturbation,
/// and the unrefined inputs'.
fn validation<L: Learner>(
    net: &L,
    aux: &L::Aux,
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
        let gt = poses(&data.val.gt, chunk);
        let (r, i) = net.val_error(
            aux,
            &Batch {
                layer,
                items: chunk,
                split: &data.val,
                rows: &rows,
                field: &f,
                input: &p,
                gt: &gt,
            },
        )?;
        refined += r;
        input += i;
    }
    Ok((refined / n as f64, input / n as f64))
}

/// The fingerprint of what a learner trains on: the approaches count only for one that
/// uses them (`approaches`), so the grasp learners' checkpoints resume whether or not
/// the data carry them.
fn data_fnv(data: &TrainData<'_>, approaches: bool) -> String {
    let mut f = util::Fnv::new();
    for g in [&data.train, &data.val] {
        f.f64s(g.gt.as_flattened());
        f.u32s(&g.object.iter().map(|&o| o as u32).collect::<Vec<_>>());
        for a in g.approach.iter().filter(|_| approaches) {
            f.u32s(&[a.len() as u32]);
            f.f64s(a.as_flattened());
        }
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

/// Epochs a RefineNet training runs: the config's, or more so that it makes at least
/// `min_steps` optimiser steps over `n` training grasps (`perturbations` copies each).
pub fn planned_epochs(cfg: &RefinenetConfig, n: usize) -> usize {
    RefineNet::schedule(cfg).planned_epochs(n)
}

pub(crate) fn checkpoint_err(path: &Path, message: impl Into<String>) -> RefinerError {
    RefinerError::Checkpoint {
        path: path.to_owned(),
        message: message.into(),
    }
}

fn write_sidecar<C: Serialize>(
    dir: &Path,
    name: &str,
    side: &Sidecar<C>,
) -> Result<(), RefinerError> {
    let text =
        serde_json::to_string_pretty(side).map_err(|e| RefinerError::Input(e.to_string()))?;
    util::atomic::write_bytes(&dir.join(name), text.as_bytes())
        .map_err(|e| checkpoint_err(&e.path, e.message))
}

/// Reads `L`'s checkpoint sidecar in `dir`.
pub fn read_learner_sidecar<L: Learner>(dir: &Path) -> Result<Sidecar<L::Config>, RefinerError> {
    let p = dir.join(L::SIDECAR);
    let text = std::fs::read_to_string(&p).map_err(|e| checkpoint_err(&p, e.to_string()))?;
    let side: Sidecar<L::Config> =
        serde_json::from_str(&text).map_err(|e| checkpoint_err(&p, e.to_string()))?;
    if side.format != L::FORMAT {
        return Err(checkpoint_err(
            &p,
            format!("format `{}`, not `{}`", side.format, L::FORMAT),
        ));
    }
    L::check_config(&side.config)
        .map_err(|(k, m)| checkpoint_err(&p, format!("config `{k}` {m}")))?;
    if !(1..=1_000_000).contains(&side.vertices) {
        return Err(checkpoint_err(
            &p,
            format!("`vertices` is {}, not a hand's", side.vertices),
        ));
    }
    Ok(side)
}

/// Reads a RefineNet checkpoint's sidecar.
pub fn read_sidecar(dir: &Path) -> Result<Sidecar, RefinerError> {
    read_learner_sidecar::<RefineNet>(dir)
}

/// Loads a trained `L` for `layer`'s hand (named `hand_model`), frozen.
pub fn load_learner<L: Learner>(
    dir: &Path,
    layer: &HandLayer,
    hand_model: &str,
) -> Result<(L, Sidecar<L::Config>), RefinerError> {
    let side = read_learner_sidecar::<L>(dir)?;
    let p = dir.join(L::SIDECAR);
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
    let mut net = L::create(&side.config, layer);
    tensors::checkpoint::restore_weights(&dir.join(L::WEIGHTS), &net.named_tensors())?;
    net.freeze();
    Ok((net, side))
}

/// Loads a trained RefineNet for `layer`'s hand (named `hand_model`), frozen.
pub fn load(
    dir: &Path,
    layer: &HandLayer,
    hand_model: &str,
) -> Result<(RefineNet, Sidecar), RefinerError> {
    load_learner::<RefineNet>(dir, layer, hand_model)
}

/// Trains (or resumes) a RefineNet into `spec.out_dir`; `progress(epoch, batch, batches,
/// loss)` after every batch. Returns the model and the sidecar written last.
pub fn train(
    spec: &TrainSpec<'_>,
    layer: &HandLayer,
    progress: impl FnMut(usize, usize, usize, f64),
) -> Result<(RefineNet, Sidecar), RefinerError> {
    fit::<RefineNet>(spec, layer, progress)
}

/// Trains (or resumes) an `L` into `spec.out_dir`; `progress(epoch, batch, batches,
/// loss)` after every batch. Returns the model and the sidecar written last.
pub fn fit<L: Learner>(
    spec: &TrainSpec<'_, L::Config>,
    layer: &HandLayer,
    mut progress: impl FnMut(usize, usize, usize, f64),
) -> Result<(L, Sidecar<L::Config>), RefinerError> {
    let cfg = spec.cfg;
    let sched = L::schedule(cfg);
    let data = spec.data;
    let n = data.train.gt.len();
    if n < 2 || data.train.object.len() != n || data.val.object.len() != data.val.gt.len() {
        return Err(RefinerError::Input(format!(
            "{} needs at least 2 training grasps, each with its object; got {n} grasps and {} objects",
            L::NAME,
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
        if L::USES_APPROACHES && g.approach.iter().any(|a| a.len() < 2) {
            return Err(RefinerError::Input(format!(
                "{} trains on approaches of at least 2 poses, one per grasp; the data have {} for {} grasps",
                L::NAME,
                g.approach.len(),
                g.gt.len()
            )));
        }
        if (L::USES_APPROACHES || !g.approach.is_empty()) && g.approach.len() != g.gt.len() {
            return Err(RefinerError::Input(format!(
                "{} approaches for {} grasps: give each grasp its approach, or none",
                g.approach.len(),
                g.gt.len()
            )));
        }
        if g.approach
            .iter()
            .flatten()
            .flatten()
            .any(|x| !x.is_finite())
        {
            return Err(RefinerError::Input(
                "a ground-truth approach is not finite".into(),
            ));
        }
    }
    std::fs::create_dir_all(&spec.out_dir)
        .map_err(|e| checkpoint_err(&spec.out_dir, e.to_string()))?;
    let _lock =
        util::lock::Lock::acquire(&spec.out_dir).map_err(|e| checkpoint_err(&e.path, e.message))?;
    tch::manual_seed(spec.seed as i64 ^ 0x5eed_4ef1);
    let net = L::create(cfg, layer);
    let (vars, mut adams) = tensors::trainable(net.named_tensors(), sched.lr);
    let aux = net.aux(layer, data)?;
    let (_, input_err) = validation(&net, &aux, layer, data, spec.seed)?;
    let mut side = Sidecar {
        format: L::FORMAT.into(),
        hand_model: spec.hand_model.clone(),
        vertices: layer.num_vertices(),
        seed: spec.seed,
        data: data.data.clone(),
        data_fnv: data_fnv(data, L::USES_APPROACHES),
        epochs_done: 0,
        epochs_planned: sched.planned_epochs(n),
        val_metric: L::VAL_METRIC.into(),
        val_input_error: input_err,
        stats: Vec::new(),
        config: cfg.clone(),
    };
    let weights = spec.out_dir.join(L::WEIGHTS);
    if spec.out_dir.join(L::SIDECAR).is_file() {
        let prev = read_learner_sidecar::<L>(&spec.out_dir)?;
        let sp = spec.out_dir.join(L::SIDECAR);
        if !L::same_training(&prev.config, &side.config)
            || prev.seed != side.seed
            || prev.hand_model != side.hand_model
            || prev.data_fnv != side.data_fnv
        {
            return Err(checkpoint_err(
                &sp,
                format!(
                    "holds a {} of another config, seed, hand or data ({}); this run's is {}: use another --out",
                    L::NAME,
                    prev.data,
                    side.data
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
                    "records {} epochs, {} {}, with other losses: not one run's files; use another --out",
                    stats.len(),
                    L::SIDECAR,
                    prev.stats.len()
                ),
            ));
        }
        side.epochs_done = stats.len();
        side.stats = stats;
        if side.epochs_done > prev.epochs_done {
            write_sidecar(&spec.out_dir, L::SIDECAR, &side)?;
        }
    }
    let bs = sched.batch_size;
    let pairs = n * sched.perturbations;
    let batches = sched.batches(n);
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
            let rows: Vec<i64> = chunk.iter().map(|&i| data.train.object[i] as i64).collect();
            let f = data.field.select_rows(&rows)?;
            let input = perturbed(
                &data.train,
                &chunk,
                &copy,
                data.noise,
                spec.seed,
                epoch as u64,
            );
            let gt = poses(&data.train.gt, &chunk);
            let loss = net.loss(
                &aux,
                &Batch {
                    layer,
                    items: &chunk,
                    split: &data.train,
                    rows: &rows,
                    field: &f,
                    input: &input,
                    gt: &gt,
                },
            )?;
            let lv = tensors::descend(&vars, &mut adams, &loss, sched.weight_decay)?;
            if !lv.is_finite() {
                return Err(RefinerError::Input(format!(
                    "the loss became {lv} at epoch {epoch}, batch {b}: training diverged (lower the {} learning rate)",
                    L::NAME
                )));
            }
            sum += lv;
            progress(epoch, b, batches, lv);
        }
        let (val, _) = validation(&net, &aux, layer, data, spec.seed)?;
        side.stats.push(EpochStats {
            epoch,
            train_loss: sum / batches as f64,
            val_error: val,
        });
        side.epochs_done = epoch + 1;
        let rows: Vec<Vec<f64>> = side.stats.iter().map(EpochStats::row).collect();
        tensors::checkpoint::save(&weights, &net.named_tensors(), &adams, STATS, &rows)?;
        write_sidecar(&spec.out_dir, L::SIDECAR, &side)?;
    }
    Ok((net, side))
}

/// Mean vertex distance (metres) of `v` to `v_gt` (`[B, V, 3]`), summed over the batch.
fn vertex_error_sum(v: &Tensor, v_gt: &Tensor) -> Result<f64, RefinerError> {
    let e = (v - v_gt)
        .square()
        .sum_dim_intlist(&[-1i64][..], false, Kind::Double)
        .sqrt()
        .mean_dim(&[1i64][..], false, Kind::Double)
        .sum(Kind::Double);
    Ok(f64::try_from(e)?)
}

impl Learner for RefineNet {
    type Config = RefinenetConfig;
    /// GrabNet's per-vertex contact weights `[V]` and the mesh's edges `[E, 2]`.
    type Aux = (Tensor, Tensor);
    const NAME: &'static str = "RefineNet";
    const FORMAT: &'static str = "tpgp-refinenet";
    const WEIGHTS: &'static str = WEIGHTS;
    const SIDECAR: &'static str = SIDECAR;
    const VAL_METRIC: &'static str = "mean vertex error against the ground truth, mm per vertex";

    fn schedule(cfg: &RefinenetConfig) -> Schedule {
        schedule_of!(cfg)
    }
    fn check_config(cfg: &RefinenetConfig) -> Result<(), (String, String)> {
        crate::train::check_section(|c| c.refinenet = cfg.clone())
    }

    fn create(cfg: &RefinenetConfig, layer: &HandLayer) -> Self {
        RefineNet::new(cfg, layer.num_vertices(), layer.device())
    }

    fn var_store(&self) -> &tch::nn::VarStore {
        &self.vs
    }

    fn var_store_mut(&mut self) -> &mut tch::nn::VarStore {
        &mut self.vs
    }

    fn aux(&self, layer: &HandLayer, data: &TrainData<'_>) -> Result<Self::Aux, RefinerError> {
        Ok((
            contact_weights(layer, data)?,
            refinenet::edges(layer.faces())?.to_device(layer.device()),
        ))
    }

    fn loss(&self, (w, edges): &Self::Aux, b: &Batch<'_>) -> Result<Tensor, RefinerError> {
        let (v_gt, d_gt) = tch::no_grad(|| -> Result<_, RefinerError> {
            let v = hand_vertices(b.layer, b.gt)?;
            let d = b.field.lookup(&v)?;
            Ok((v, d))
        })?;
        let out = self.forward(b.layer, b.field, b.input, true)?;
        let d = b.field.lookup(&out.vertices)?;
        let [l1, l2, l3] = losses(&out.vertices, &v_gt, &d, &d_gt, w, edges, &self.config);
        Ok(l1 + l2 + l3)
    }

    fn val_error(&self, _: &Self::Aux, b: &Batch<'_>) -> Result<(f64, f64), RefinerError> {
        let v_gt = hand_vertices(b.layer, b.gt)?;
        let out = self.forward(b.layer, b.field, b.input, false)?;
        Ok((
            vertex_error_sum(&out.vertices, &v_gt)? * 1000.0,
            vertex_error_sum(&hand_vertices(b.layer, b.input)?, &v_gt)? * 1000.0,
        ))
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A RefineNet sidecar written before the learners shared one format (its error
    /// fields named in millimetres, no `val_metric`) still reads, with the same values.
    #[test]
    fn a_sidecar_of_the_earlier_format_still_reads() {
        let cfg = serde_json::to_string(&RefinenetConfig::default()).unwrap();
        let old = format!(
            r#"{{"format": "tpgp-refinenet", "hand_model": "open-hand", "vertices": 1300,
            "seed": 0, "data": "d", "data_fnv": "42", "epochs_done": 2, "epochs_planned": 2,
            "val_input_vertex_mm": 17.5,
            "stats": [{{"epoch": 0, "train_loss": 1.25, "val_vertex_mm": 18.5}},
                      {{"epoch": 1, "train_loss": 0.5, "val_vertex_mm": 16.75}}],
            "config": {cfg}}}"#
        );
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(SIDECAR), old).unwrap();
        let side = read_sidecar(dir.path()).unwrap();
        assert_eq!(side.val_input_error, 17.5);
        assert_eq!(side.stats[1].val_error, 16.75);
        assert_eq!(side.val_metric, RefineNet::VAL_METRIC);
        assert!(side.is_complete());
        // ContactNet reads its own file name, not this one.
        let e = read_learner_sidecar::<crate::ContactNet>(dir.path());
        assert!(e.is_err());
    }

    #[test]
    fn a_sidecar_asking_for_an_absurd_network_is_refused_before_one_is_built() {
        let dir = tempfile::tempdir().unwrap();
        let write = |cfg: &RefinenetConfig, vertices: i64| {
            let side = Sidecar {
                format: RefineNet::FORMAT.into(),
                hand_model: "open-hand".into(),
                vertices,
                seed: 0,
                data: "d".into(),
                data_fnv: "42".into(),
                epochs_done: 1,
                epochs_planned: 1,
                val_metric: RefineNet::VAL_METRIC.into(),
                val_input_error: 1.0,
                stats: Vec::new(),
                config: cfg.clone(),
            };
            let text = serde_json::to_string(&side).unwrap();
            std::fs::write(dir.path().join(SIDECAR), text).unwrap();
        };
        write(&RefinenetConfig::default(), 1300);
        assert!(read_sidecar(dir.path()).is_ok());
        let huge = RefinenetConfig {
            hidden: 3_000_000_000,
            ..RefinenetConfig::default()
        };
        write(&huge, 1300);
        let e = read_sidecar(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains(SIDECAR) && e.contains("refinenet.hidden") && e.contains("3000000000"),
            "{e}"
        );
        write(&RefinenetConfig::default(), -4);
        let e = read_sidecar(dir.path()).unwrap_err().to_string();
        assert!(e.contains("`vertices` is -4"), "{e}");
    }
}
