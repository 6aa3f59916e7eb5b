//! Training, checkpoints and resumption.
//!
//! A checkpoint is `hposer.safetensors` (every network variable under its VarStore name,
//! the optimiser's moments under `adam.<name>.{m,v,t}`, and the per-epoch losses under
//! `checkpoint.stats`) and `hposer.json` (the architecture, data, seed, epochs done and
//! per-epoch losses). Both are written atomically after every epoch, the weights first;
//! [`train`] continues from them when they exist, taking the epochs done from the
//! weights, so a kill between the two writes loses nothing. Every
//! random draw of epoch e comes from the seed and e alone, so an interrupted run resumed
//! from its checkpoint ends with the same weights as an uninterrupted one. libtorch's
//! generator is global to the process: while a training runs nothing else in the
//! process may draw from it — another training, or creating a network.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::HposerError;
use crate::model::{Hposer, Space};
use crate::rotation::geodesic;
use mano::layer::rodrigues;
use mano::{HandLayer, HandParams};
use tensors::Adam;
use tpgp_config::{Activation, HposerConfig};

pub const WEIGHTS: &str = "hposer.safetensors";
pub const SIDECAR: &str = "hposer.json";
/// The checkpoint's per-epoch losses in the weights file, `[epochs done, 3]` f64: epoch,
/// training loss, held-out vertex error (mm).
const STATS: &str = "checkpoint.stats";

/// Losses of one epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    pub epoch: usize,
    pub train_loss: f64,
    /// Mean per-vertex reconstruction error on the held-out split, millimetres.
    pub val_vertex_mm: f64,
}

impl EpochStats {
    /// A checkpoint's statistics row (epoch, training loss, held-out error).
    pub fn from_row(r: &[f64]) -> Self {
        Self {
            epoch: r[0] as usize,
            train_loss: r[1],
            val_vertex_mm: r[2],
        }
    }

    pub fn row(&self) -> Vec<f64> {
        vec![self.epoch as f64, self.train_loss, self.val_vertex_mm]
    }
}

/// The checkpoint's sidecar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    pub format: String,
    pub dim_z: i64,
    pub hidden: i64,
    pub dropout: f64,
    pub seed: u64,
    pub data: String,
    pub epochs_done: usize,
    /// Epochs the training is planned for ([`planned_epochs`]; 0 in older files).
    #[serde(default)]
    pub epochs_planned: usize,
    pub stats: Vec<EpochStats>,
    pub config: HposerConfig,
    /// FNV-1a of the training corpus (its poses as f32): a resumed run must train on the
    /// same one. Absent in older files (not checked then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corpus_fnv: Option<String>,
    /// The hidden nonlinearity the weights were trained with; absent in files from
    /// before it could be chosen, which all used LeakyReLU.
    #[serde(default = "legacy_activation")]
    pub activation: Activation,
    /// For a robot hand's prior: its joint space (absent: MANO's θp).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints: Option<JointSpace>,
}

/// A robot hand's joint space, as a prior over it records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointSpace {
    /// The hand's name (a checkpoint is refused for another hand).
    pub hand: String,
    /// The joints in pose order, and their limits (radians).
    pub names: Vec<String>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

impl JointSpace {
    /// The model's [`Space`], the limits checked (as many as names, finite, lower <
    /// upper).
    pub fn space(&self) -> Result<Space, HposerError> {
        let n = self.names.len();
        if n == 0 || self.lower.len() != n || self.upper.len() != n {
            return Err(HposerError::Input(format!(
                "a joint space needs as many lower and upper limits as joints ({n}), got {} and {}",
                self.lower.len(),
                self.upper.len()
            )));
        }
        for (k, name) in self.names.iter().enumerate() {
            let (l, u) = (self.lower[k], self.upper[k]);
            if !(l.is_finite() && u.is_finite() && l < u) {
                return Err(HposerError::Input(format!(
                    "joint `{name}` of `{}` has limits [{l}, {u}]: a prior needs a finite, non-empty range",
                    self.hand
                )));
            }
        }
        Ok(Space::Joints {
            lower: self.lower.clone(),
            upper: self.upper.clone(),
        })
    }
}

/// The hand a prior is trained through: MANO's layer (θp), or any differentiable hand
/// with a joint space (the prior's values after a wrist at rest).
#[derive(Clone, Copy)]
pub enum Body<'a> {
    Mano(&'a HandLayer),
    Joints(&'a dyn mano::DiffHand),
}

impl Body<'_> {
    fn device(&self) -> Device {
        match self {
            Body::Mano(l) => l.device(),
            Body::Joints(h) => h.device(),
        }
    }

    /// Vertices and joints of poses `[N, theta_dim]` with the wrist at rest.
    fn points(&self, theta: &Tensor) -> Result<(Tensor, Tensor), HposerError> {
        match self {
            Body::Mano(l) => vertices(l, theta),
            Body::Joints(h) => {
                let n = theta.size()[0];
                let wrist = Tensor::zeros([n, 6], (theta.kind(), theta.device()));
                let o = h.pose(&Tensor::cat(&[wrist, theta.to_kind(h.kind())], 1))?;
                Ok((o.vertices, o.joints))
            }
        }
    }
}

fn legacy_activation() -> Activation {
    Activation::LeakyRelu
}

impl Sidecar {
    /// Whether the planned training has finished (older files: the config's epochs).
    pub fn is_complete(&self) -> bool {
        let target = if self.epochs_planned > 0 {
            self.epochs_planned
        } else {
            self.config.epochs
        };
        self.epochs_done >= target
    }
}

/// Epochs a training runs: the config's, or more so that it makes at least
/// `min_steps` optimiser steps on a corpus of `n` poses (all of them trained on when
/// `held_out` poses are given, else all but `val_fraction`).
pub fn planned_epochs(cfg: &HposerConfig, n: usize, held_out: bool) -> usize {
    let n_val = if held_out {
        0
    } else {
        ((n as f64 * cfg.val_fraction).round() as usize).clamp(1, n.saturating_sub(2).max(1))
    };
    let batches = (n.saturating_sub(n_val) / cfg.batch_size.max(1)).max(1);
    cfg.epochs.max(cfg.min_steps.div_ceil(batches))
}

/// Hand vertices of θp `[N, 45]` with the wrist at rest: `[N, V, 3]`.
fn vertices(layer: &HandLayer, theta: &Tensor) -> Result<(Tensor, Tensor), HposerError> {
    let z = Tensor::zeros([theta.size()[0], 3], (theta.kind(), theta.device()));
    let o = layer.forward(&HandParams {
        transl: &z,
        global_orient: &z,
        hand_pose: theta,
        betas: None,
    })?;
    Ok((o.vertices, o.joints))
}

/// Mean per-vertex Euclidean reconstruction error (mm) of `theta` through the model.
pub fn reconstruction_mm(
    model: &Hposer,
    layer: &HandLayer,
    theta: &Tensor,
) -> Result<f64, HposerError> {
    reconstruction_mm_in(model, Body::Mano(layer), theta)
}

/// [`reconstruction_mm`] through any [`Body`] (a robot hand: its planning points).
pub fn reconstruction_mm_in(
    model: &Hposer,
    body: Body<'_>,
    theta: &Tensor,
) -> Result<f64, HposerError> {
    let _guard = tch::no_grad_guard();
    let (a, _) = body.points(theta)?;
    let (b, _) = body.points(&model.reconstruct(theta))?;
    let e = (a - b)
        .square()
        .sum_dim_intlist(&[-1i64][..], false, Kind::Float)
        .sqrt()
        .mean(Kind::Float);
    Ok(f64::try_from(e)? * 1000.0)
}

/// VPoser's loss for one batch.
///
/// In a joint space the early epochs' rotation term is the geodesic's analogue there:
/// the mean absolute angle error of each joint (radians), weighted as the geodesic.
fn loss(
    model: &Hposer,
    body: Body<'_>,
    theta: &Tensor,
    cfg: &HposerConfig,
    early: bool,
) -> Result<Tensor, HposerError> {
    let (mu, sigma) = model.encode(theta, true);
    let z = &mu + &sigma * mu.randn_like();
    let (rec, rot) = match model.space {
        Space::Mano => {
            let rot = model.decode_matrices(&z, true);
            let rec =
                crate::rotation::matrix_to_axis_angle(&rot.reshape([-1, 3, 3])).reshape([-1, 45]);
            (rec, Some(rot))
        }
        Space::Joints { .. } => (model.decode(&z, true), None),
    };
    let kl = ((-sigma.log()) + (sigma.square() + mu.square()) / 2.0 - 0.5)
        .sum_dim_intlist(&[-1i64][..], false, Kind::Float)
        .mean(Kind::Float);
    let (v_in, j_in) = body.points(theta)?;
    let (v_rec, j_rec) = body.points(&rec)?;
    let mut total =
        kl * cfg.kl_weight + (&v_in - &v_rec).abs().mean(Kind::Float) * cfg.vertex_l1_weight;
    if early {
        let angles = match rot {
            Some(rot) => {
                let r_in = rodrigues(&theta.reshape([-1, 3])).reshape([-1, 15, 3, 3]);
                geodesic(&r_in.reshape([-1, 3, 3]), &rot.reshape([-1, 3, 3]))
            }
            None => (theta - &rec).abs().mean(Kind::Float),
        };
        total = total
            + angles * cfg.geodesic_weight
            + (j_in - j_rec).abs().mean(Kind::Float) * cfg.joint_l1_weight;
    }
    Ok(total)
}

/// Writes the checkpoint (weights + optimiser state, then the sidecar).
fn save(
    dir: &Path,
    model: &Hposer,
    adams: &[(String, Adam)],
    side: &Sidecar,
) -> Result<(), HposerError> {
    // The epochs these weights have seen, with their losses: the sidecar is written after
    // the weights, so after a kill between the two only this is current.
    let rows: Vec<Vec<f64>> = side.stats.iter().map(EpochStats::row).collect();
    tensors::checkpoint::save(
        &dir.join(WEIGHTS),
        &model.named_tensors(),
        adams,
        STATS,
        &rows,
    )?;
    write_sidecar(dir, side)
}

fn write_sidecar(dir: &Path, side: &Sidecar) -> Result<(), HposerError> {
    let text = serde_json::to_string_pretty(side).map_err(|e| HposerError::Input(e.to_string()))?;
    util::atomic::write_bytes(&dir.join(SIDECAR), text.as_bytes()).map_err(|e| {
        HposerError::Checkpoint {
            path: e.path,
            message: e.message,
        }
    })
}

/// Reads a checkpoint's sidecar.
pub fn read_sidecar(dir: &Path) -> Result<Sidecar, HposerError> {
    let p = dir.join(SIDECAR);
    let text = std::fs::read_to_string(&p).map_err(|e| HposerError::Checkpoint {
        path: p.clone(),
        message: e.to_string(),
    })?;
    let side: Sidecar = serde_json::from_str(&text).map_err(|e| HposerError::Checkpoint {
        path: p.clone(),
        message: e.to_string(),
    })?;
    // The sizes the network is built from, checked with the rest of the section as a
    // config file's are: a damaged sidecar must not ask for a network of absurd size.
    let checked = (|| {
        let size = |key: &str, v: i64| {
            usize::try_from(v).map_err(|_| format!("`{key}` is {v}, not a size"))
        };
        let hposer = tpgp_config::HposerConfig {
            dim_z: size("dim_z", side.dim_z)?,
            hidden: size("hidden", side.hidden)?,
            dropout: side.dropout,
            ..side.config.clone()
        };
        let c = tpgp_config::Config {
            hposer,
            ..Default::default()
        };
        c.validate().map_err(|(k, m)| format!("`{k}` {m}"))
    })();
    match checked {
        Ok(()) => Ok(side),
        Err(message) => Err(HposerError::Checkpoint { path: p, message }),
    }
}

/// Loads a trained model (eval use) from a checkpoint folder, its weights frozen: a
/// planner's backward pass then computes only the gradient it needs (w.r.t. Z), not
/// weight gradients that would pile up unused.
pub fn load(dir: &Path, device: Device) -> Result<(Hposer, Sidecar), HposerError> {
    let side = read_sidecar(dir)?;
    let space = match &side.joints {
        None => Space::Mano,
        Some(j) => j.space().map_err(|e| HposerError::Checkpoint {
            path: dir.join(SIDECAR),
            message: e.to_string(),
        })?,
    };
    let mut model = Hposer::in_space(
        side.dim_z,
        side.hidden,
        side.dropout,
        side.activation,
        space,
        device,
    );
    restore(dir, &model, None)?;
    model.vs.freeze();
    Ok((model, side))
}

/// Loads a checkpoint's weights into `model`. To resume training (`adams` given), also
/// the optimiser state, and returns the per-epoch losses the weights file records (its
/// epochs done are their number); loading for use reads the weights only.
fn restore(
    dir: &Path,
    model: &Hposer,
    adams: Option<&mut [(String, Adam)]>,
) -> Result<Vec<EpochStats>, HposerError> {
    let path = dir.join(WEIGHTS);
    tensors::checkpoint::restore_weights(&path, &model.named_tensors())?;
    let Some(adams) = adams else {
        return Ok(Vec::new());
    };
    let rows = tensors::checkpoint::restore_state(&path, adams, STATS, 3)?;
    Ok(rows.iter().map(|r| EpochStats::from_row(r)).collect())
}

/// What to train on and where to keep checkpoints.
pub struct TrainSpec<'a> {
    pub cfg: &'a HposerConfig,
    pub seed: u64,
    /// `[N, 45]` finger poses.
    pub corpus: &'a Tensor,
    /// Poses to validate on instead of a random `val_fraction` of the corpus — e.g.
    /// other objects' (`[M, 45]`); then the whole corpus is trained on.
    pub held_out: Option<&'a Tensor>,
    /// One line saying what the corpus is (recorded in the sidecar).
    pub data: String,
    pub out_dir: PathBuf,
    /// Stop after this many epochs in this call (None: all); for interruption tests.
    pub stop_after: Option<usize>,
    /// A robot hand's joint space (`None`: MANO's θp); its poses are the corpus's rows.
    pub joints: Option<JointSpace>,
}

/// Trains (or resumes training of) an HPoser over MANO's θp through `layer`;
/// `progress(epoch, batch, batches, loss)` is called after every batch. Returns the model
/// and the sidecar written last.
pub fn train(
    spec: &TrainSpec<'_>,
    layer: &HandLayer,
    progress: impl FnMut(usize, usize, usize, f64),
) -> Result<(Hposer, Sidecar), HposerError> {
    train_in(spec, Body::Mano(layer), progress)
}

/// [`train`] through any [`Body`]: a robot hand's prior (`spec.joints` given) trains
/// through its differentiable hand, the vertex terms on its planning points.
pub fn train_in(
    spec: &TrainSpec<'_>,
    body: Body<'_>,
    mut progress: impl FnMut(usize, usize, usize, f64),
) -> Result<(Hposer, Sidecar), HposerError> {
    let cfg = spec.cfg;
    let space = match (&spec.joints, body) {
        (None, Body::Mano(_)) => Space::Mano,
        (Some(j), Body::Joints(h)) => {
            let space = j.space()?;
            if h.pose_dim() != 6 + space.dim() {
                return Err(HposerError::Input(format!(
                    "the joint space of `{}` has {} joints, the hand's poses {} values (6 + joints)",
                    j.hand,
                    space.dim(),
                    h.pose_dim()
                )));
            }
            space
        }
        _ => {
            return Err(HposerError::Input(
                "a MANO prior trains through MANO's layer, a joint-space prior through its hand"
                    .into(),
            ));
        }
    };
    let d = space.dim();
    let n = spec.corpus.size()[0];
    if spec.corpus.size() != [n, d] || n < 10 {
        return Err(HposerError::Input(format!(
            "the corpus must be [N ≥ 10, {d}], got {:?}",
            spec.corpus.size()
        )));
    }
    if !bool::try_from(spec.corpus.isfinite().all())? {
        return Err(HposerError::Input(
            "the corpus contains NaN or infinite poses".into(),
        ));
    }
    std::fs::create_dir_all(&spec.out_dir).map_err(|e| HposerError::Checkpoint {
        path: spec.out_dir.clone(),
        message: e.to_string(),
    })?;
    // One trainer of a checkpoint folder at a time.
    let _lock = util::lock::Lock::acquire(&spec.out_dir).map_err(|e| HposerError::Checkpoint {
        path: e.path,
        message: e.message,
    })?;
    let device = body.device();
    let data = spec.corpus.to_kind(Kind::Float).to_device(device);
    let held = match spec.held_out {
        Some(h) => {
            let m = h.size()[0];
            if h.size() != [m, d] || m < 1 {
                return Err(HposerError::Input(format!(
                    "the held-out poses must be [M ≥ 1, {d}], got {:?}",
                    h.size()
                )));
            }
            if !bool::try_from(h.isfinite().all())? {
                return Err(HposerError::Input(
                    "the held-out poses contain NaN or infinite values".into(),
                ));
            }
            Some(h.to_kind(Kind::Float).to_device(device))
        }
        None => None,
    };
    let corpus_fnv = {
        let mut f = util::Fnv::new();
        for t in std::iter::once(&data).chain(held.as_ref()) {
            f.f64s(&Vec::<f64>::try_from(
                t.to_device(Device::Cpu)
                    .to_kind(Kind::Double)
                    .flatten(0, -1),
            )?);
        }
        f.hex()
    };
    let (val, tr) = match held {
        Some(h) => (h, data.shallow_clone()),
        None => {
            // The split depends on the seed only.
            tch::manual_seed(spec.seed as i64);
            let perm = Tensor::randperm(n, (Kind::Int64, device));
            let n_val = ((n as f64 * cfg.val_fraction).round() as i64).clamp(1, n - 2);
            (
                data.index_select(0, &perm.narrow(0, 0, n_val)),
                data.index_select(0, &perm.narrow(0, n_val, n - n_val)),
            )
        }
    };
    if let Space::Joints { lower, upper } = &space {
        // Poses outside the limits would be reconstructed at best at a limit.
        let t = Tensor::cat(&[&data, &val], 0);
        let lo = Tensor::from_slice(lower)
            .view([1, d])
            .to_kind(Kind::Float)
            .to_device(device);
        let hi = Tensor::from_slice(upper)
            .view([1, d])
            .to_kind(Kind::Float)
            .to_device(device);
        let outside = t
            .lt_tensor(&(lo - 1e-4))
            .logical_or(&t.gt_tensor(&(hi + 1e-4)));
        if bool::try_from(outside.any())? {
            return Err(HposerError::Input(
                "the corpus holds a pose outside the hand's joint limits".into(),
            ));
        }
    }
    tch::manual_seed(spec.seed as i64 ^ 0x5eed);
    let model = Hposer::in_space(
        cfg.dim_z as i64,
        cfg.hidden as i64,
        cfg.dropout,
        cfg.activation,
        space,
        device,
    );
    let (vars, mut adams) = tensors::trainable(model.named_tensors(), cfg.lr);
    let mut side = Sidecar {
        format: "tpgp-hposer".into(),
        dim_z: cfg.dim_z as i64,
        hidden: cfg.hidden as i64,
        dropout: cfg.dropout,
        seed: spec.seed,
        data: spec.data.clone(),
        epochs_done: 0,
        epochs_planned: planned_epochs(cfg, n as usize, spec.held_out.is_some()),
        stats: Vec::new(),
        config: cfg.clone(),
        corpus_fnv: Some(corpus_fnv),
        activation: cfg.activation,
        joints: spec.joints.clone(),
    };
    if spec.out_dir.join(SIDECAR).is_file() {
        let prev = read_sidecar(&spec.out_dir)?;
        if prev.joints != side.joints {
            return Err(HposerError::Checkpoint {
                path: spec.out_dir.join(SIDECAR),
                message: "holds a prior over another pose space (another hand, or MANO's θp against a robot's joints): use another --out".into(),
            });
        }
        if prev.dim_z != side.dim_z
            || prev.hidden != side.hidden
            || prev.seed != side.seed
            || prev.activation != side.activation
        {
            return Err(HposerError::Checkpoint {
                path: spec.out_dir.join(SIDECAR),
                message: format!(
                    "holds dz {} / hidden {} / seed {}; this run asks for {} / {} / {}: use another --out",
                    prev.dim_z, prev.hidden, prev.seed, side.dim_z, side.hidden, side.seed
                ),
            });
        }
        if prev.corpus_fnv.is_some() && prev.corpus_fnv != side.corpus_fnv {
            return Err(HposerError::Checkpoint {
                path: spec.out_dir.join(SIDECAR),
                message: format!(
                    "holds a model trained on another corpus ({}); this run's is {}: use another --out",
                    prev.data, side.data
                ),
            });
        }
        // The weights are written before the sidecar: after a kill between the two, the
        // sidecar is an epoch behind and the weights' own record is the one to go on.
        let stats = restore(&spec.out_dir, &model, Some(&mut adams))?;
        if stats.len() < prev.stats.len() || stats[..prev.stats.len()] != prev.stats[..] {
            return Err(HposerError::Checkpoint {
                path: spec.out_dir.join(WEIGHTS),
                message: format!(
                    "records {} epochs, {} records {}, with other losses: the two files are \
                     not of one run; use another --out",
                    stats.len(),
                    SIDECAR,
                    prev.stats.len()
                ),
            });
        }
        let behind = stats.len() > prev.stats.len();
        side.epochs_done = stats.len();
        side.stats = stats;
        if behind {
            write_sidecar(&spec.out_dir, &side)?;
        }
    }
    let bs = cfg.batch_size as i64;
    let n_tr = tr.size()[0];
    let batches = (n_tr / bs).max(1);
    let mut ran = 0;
    for epoch in side.epochs_done..side.epochs_planned {
        if spec.stop_after.is_some_and(|s| ran >= s) {
            break;
        }
        tch::manual_seed(
            (spec.seed as i64)
                .wrapping_mul(1_000_003)
                .wrapping_add(epoch as i64),
        );
        let order = Tensor::randperm(n_tr, (Kind::Int64, device));
        let mut sum = 0.0;
        for b in 0..batches {
            let idx = order.narrow(0, b * bs, bs.min(n_tr - b * bs));
            if idx.size()[0] < 2 {
                continue;
            }
            let l = loss(
                &model,
                body,
                &tr.index_select(0, &idx),
                cfg,
                cfg.extra_terms_until_epoch.is_none_or(|e| epoch < e),
            )?;
            let lv = tensors::descend(&vars, &mut adams, &l, 0.0)?;
            if !lv.is_finite() {
                return Err(HposerError::Input(format!(
                    "the loss became {lv} at epoch {epoch}, batch {b}: training diverged (lower hposer.lr)"
                )));
            }
            sum += lv;
            progress(epoch, b as usize, batches as usize, lv);
        }
        let val_mm = reconstruction_mm_in(&model, body, &val)?;
        side.stats.push(EpochStats {
            epoch,
            train_loss: sum / batches as f64,
            val_vertex_mm: val_mm,
        });
        side.epochs_done = epoch + 1;
        save(&spec.out_dir, &model, &adams, &side)?;
        ran += 1;
    }
    Ok((model, side))
}
