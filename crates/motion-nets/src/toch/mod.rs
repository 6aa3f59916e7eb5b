//! TOCH (Zhou et al., ECCV 2022), reimplemented on this hand layer: object-centric
//! spatio-temporal correspondence fields, a network that denoises them, and the fitting
//! of a hand motion to the denoised field.
//!
//! **Field** ([`field`]): each frame's object surface points carry 11 features — the
//! point (centred on the object, over its radius), whether it corresponds to a hand
//! point, that hand point at rest (canonical), the signed distance to it along the
//! object's normal, the normal.
//!
//! **Network** ([`Toch`], TOCH's `TemporalPointAE`): four spatio-temporal PointNet
//! blocks (per-point layers, a max over the frame's points, the global feature joined
//! to the local one, a residual layer, normalisation over channels), a bidirectional GRU
//! over the frames' global features, a latent code per frame, a second bidirectional
//! GRU, and four decoder blocks on each decoder point (its position and normal with the
//! frame's code) that predict the mask (a logit), the canonical hand point and ten times
//! the distance (ours: those two heads start at zero). Widths are `toch.width` × 1, 2,
//! 4, 8 (TOCH 32). Losses (TOCH's): BCE on
//! the mask with positive weight 6, + 20 · MSE of the hand points and + 5 · MSE of the
//! distances weighted by a softmax of −|10 d| over each frame's corresponding points,
//! both on the ground truth's corresponding points. Training: the train split's
//! ground-truth approaches (retimed to `toch.window` frames) against the input each
//! method sees at test time — the straight line from the approach's start to the grasp
//! perturbed with the benchmark's noise model (TOCH's magnitudes); encoder and decoder
//! points drawn afresh from each object's `pool`, the object turned about the vertical
//! at random and the window reversed in time with probability ½ (TOCH's augmentations).
//!
//! **Fitting** ([`TochPlanner`]): the straight line from the start to the target is the
//! input motion; its field is denoised; each object point the network marks pins the
//! nearest point of the rest hand to its predicted canonical hand point to `p + d n` on
//! the object; Adam fits the motion to those pins from the input motion, first the wrist
//! alone, then every parameter with TOCH's finger-pose smoothness, joint acceleration
//! and finger-pose prior terms. The start frame is held (every method starts there).

pub mod field;

use std::time::Instant;

use mano::HandLayer;
use rayon::prelude::*;
use refiners::RefinerError;
use refiners::grasptta::object_points;
use refiners::refinenet::zero;
use refiners::train::{Batch, Learner, Schedule, TrainData, hand_vertices};
use sdf::GridSdf;
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};
use tpgp_config::TochConfig;
use tpgp_opt::{Plan, PlanError, TrajectoryPlanner, check_problem, mapping};

pub use field::{HandGeometry, correspondence};

/// The network's input features per point.
const FEATURES: i64 = 11;
/// The network predicts ten times the distance (TOCH's scale).
const DIST_SCALE: f64 = 10.0;

/// Normalisation over channels (the last dimension), no affine part (TOCH's LayerNorm).
fn channel_norm(x: &Tensor) -> Tensor {
    let mean = x.mean_dim(&[-1i64][..], true, x.kind());
    let var = x.var_dim(&[-1i64][..], true, true);
    (x - mean) / (var + 1e-5).sqrt()
}

/// One spatio-temporal PointNet block on `[B, T, N, C]`: three per-point layers, a max
/// over the points; `global`: that `[B, T, W]`, normalised; else it joins the first
/// layer's local features (`[B, T, N, 2W]`) with a residual layer, normalised.
struct Block {
    layers: [nn::Linear; 3],
    last: Option<nn::Linear>,
}

impl Block {
    fn new(p: nn::Path, input: i64, width: i64, global: bool) -> Self {
        Self {
            layers: [
                nn::linear(&p / "l0", input, width, Default::default()),
                nn::linear(&p / "l1", width, width, Default::default()),
                nn::linear(&p / "l2", width, width, Default::default()),
            ],
            last: (!global)
                .then(|| nn::linear(&p / "last", 2 * width, 2 * width, Default::default())),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let local = self.layers[0].forward(x).relu();
        let h = self.layers[2].forward(&self.layers[1].forward(&local).relu());
        let g = h.amax(&[2i64][..], false);
        match &self.last {
            None => channel_norm(&g),
            Some(last) => {
                let n = x.size()[2];
                let cat = Tensor::cat(&[g.unsqueeze(2).expand([-1, -1, n, -1], false), local], -1);
                channel_norm(&(&cat + last.forward(&cat)))
            }
        }
    }
}

/// The network's prediction at the decoder points: the mask's logit `[B, T, N]`, the
/// canonical hand point `[B, T, N, 3]` and the signed distance (metres) `[B, T, N]`.
pub struct Prediction {
    pub mask_logit: Tensor,
    pub hand: Tensor,
    pub dist: Tensor,
}

/// TOCH's denoising network (a VarStore of its variables).
pub struct Toch {
    pub vs: nn::VarStore,
    pub config: TochConfig,
    /// The hand's vertex count it was made for.
    pub vertices: i64,
    enc: [Block; 4],
    enc_rnn: nn::GRU,
    latent: nn::Linear,
    dec_rnn: nn::GRU,
    dec: [Block; 4],
    out_mask: nn::Linear,
    out_hand: nn::Linear,
    out_dist: nn::Linear,
}

impl Toch {
    /// A freshly initialised network for a hand of `vertices` vertices (weights from
    /// tch's generator: seed it first).
    pub fn new(cfg: &TochConfig, vertices: i64, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        let w = cfg.width as i64;
        let bi = nn::RNNConfig {
            bidirectional: true,
            batch_first: true,
            ..Default::default()
        };
        let z = cfg.latent as i64;
        Self {
            enc: [
                Block::new(&p / "enc0", FEATURES, w, false),
                Block::new(&p / "enc1", 2 * w, 2 * w, false),
                Block::new(&p / "enc2", 4 * w, 4 * w, false),
                Block::new(&p / "enc3", 8 * w, 8 * w, true),
            ],
            enc_rnn: nn::gru(&p / "enc_rnn", 8 * w, 8 * w, bi),
            latent: nn::linear(&p / "latent", 16 * w, z, Default::default()),
            dec_rnn: nn::gru(&p / "dec_rnn", z, 4 * w, bi),
            dec: [
                Block::new(&p / "dec0", 8 * w + 6, 4 * w, false),
                Block::new(&p / "dec1", 8 * w, 2 * w, false),
                Block::new(&p / "dec2", 4 * w, w, false),
                Block::new(&p / "dec3", 2 * w + 1, (w / 2).max(1), false),
            ],
            out_mask: nn::linear(&p / "out_mask", 2 * w, 1, Default::default()),
            // Ours: the regression heads start at zero (the hand's centroid, on the
            // surface), so their first steps are not spent unlearning a random offset.
            out_hand: nn::linear(&p / "out_hand", 2 * (w / 2).max(1), 3, zero()),
            out_dist: nn::linear(&p / "out_dist", 2 * (w / 2).max(1), 1, zero()),
            vs,
            vertices,
            config: cfg.clone(),
        }
    }

    /// The denoised field at decoder points `cond` (`[B, T, N', 6]`: normalised position
    /// and normal) of the input field `x` (`[B, T, N, 11]`).
    pub fn forward(&self, x: &Tensor, cond: &Tensor) -> Result<Prediction, RefinerError> {
        let (s, c) = (x.size(), cond.size());
        if s.len() != 4 || s[3] != FEATURES || c.len() != 4 || c[..2] != s[..2] || c[3] != 6 {
            return Err(RefinerError::Input(format!(
                "TOCH takes a [B, T, N, {FEATURES}] field and [B, T, N', 6] decoder points; got {s:?} and {c:?}"
            )));
        }
        let dev = self.vs.device();
        let x = x.to_kind(Kind::Float).to_device(dev);
        let cond = cond.to_kind(Kind::Float).to_device(dev);
        let mut h = x;
        for b in &self.enc {
            h = b.forward(&h).relu();
        }
        use nn::RNN;
        let (h, _) = self.enc_rnn.seq(&h);
        let z = self.latent.forward(&h);
        let (d, _) = self.dec_rnn.seq(&z);
        let n = c[2];
        let mut h = Tensor::cat(&[d.unsqueeze(2).expand([-1, -1, n, -1], false), cond], -1);
        for b in &self.dec[..3] {
            h = b.forward(&h).relu();
        }
        let mask = self.out_mask.forward(&h);
        let h = self.dec[3]
            .forward(&Tensor::cat(&[&h, &mask.sigmoid()], -1))
            .relu();
        Ok(Prediction {
            mask_logit: mask.squeeze_dim(-1),
            hand: self.out_hand.forward(&h),
            dist: self.out_dist.forward(&h).squeeze_dim(-1) / DIST_SCALE,
        })
    }
}

/// Each object's surface points and what normalises them: the pool `[R, P, 3]`, its
/// outward normals `[R, P, 3]`, centroid `[R, 3]` and radius `[R]` (f64, CPU).
pub struct Pool {
    pub points: Tensor,
    pub normals: Tensor,
    pub centre: Tensor,
    pub radius: Tensor,
}

impl Pool {
    /// `n` surface points of each of `field`'s rows ([`object_points`]).
    pub fn new(field: &GridSdf, n: usize) -> Result<Self, RefinerError> {
        let _g = tch::no_grad_guard();
        let points = object_points(field, n, Kind::Double)?;
        let normals = refiners::contactopt::surface_normals(field, &points)?.to_kind(Kind::Double);
        let centre = points.mean_dim(&[1i64][..], false, Kind::Double);
        let radius = (&points - centre.unsqueeze(1))
            .norm_scalaropt_dim(2, [-1], false)
            .amax(&[1i64][..], false)
            .clamp_min(1e-6);
        Ok(Self {
            points,
            normals,
            centre,
            radius,
        })
    }

    fn rows(&self, rows: &[i64]) -> Self {
        let idx = Tensor::from_slice(rows);
        Self {
            points: self.points.index_select(0, &idx),
            normals: self.normals.index_select(0, &idx),
            centre: self.centre.index_select(0, &idx),
            radius: self.radius.index_select(0, &idx),
        }
    }

    /// Points `idx` (`[B, N]`) of each row: positions and normals `[B, N, 3]`.
    fn pick(&self, idx: &Tensor) -> (Tensor, Tensor) {
        let i = idx.unsqueeze(-1).expand([-1, -1, 3], false);
        (
            self.points.gather(1, &i, false),
            self.normals.gather(1, &i, false),
        )
    }

    /// Positions `[B, N, 3]` centred on each row's object over its radius.
    fn normalise(&self, p: &Tensor) -> Tensor {
        (p - self.centre.unsqueeze(1)) / self.radius.view([-1, 1, 1])
    }
}

/// `[B, T, 51]` motions retimed to `frames` poses: each approach resampled linearly in
/// its parameters at evenly spaced times.
fn retimed(approaches: &[&[[f64; 51]]], frames: usize) -> Tensor {
    let mut flat = Vec::with_capacity(approaches.len() * frames * 51);
    for a in approaches {
        let last = a.len().saturating_sub(1);
        for f in 0..frames {
            let x = f as f64 * last as f64 / (frames - 1).max(1) as f64;
            let (i, w) = (x.floor() as usize, x - x.floor());
            let (p, q) = (a[i.min(last)], a[(i + 1).min(last)]);
            flat.extend((0..51).map(|k| p[k] + w * (q[k] - p[k])));
        }
    }
    Tensor::from_slice(&flat).view([approaches.len() as i64, frames as i64, 51])
}

/// The network's inputs of motions `poses` (`[B, T, 51]`) on `field`'s rows: the
/// encoder's field at points `(p, n)` and the decoder's conditioning at `(q, m)` (all
/// `[B, N, 3]`, world), normalised by `pool`, both turned about the vertical by `yaw`
/// (`[B]`, radians). Returns the features `[B, T, N, 11]` and `[B, T, N', 6]`.
#[allow(clippy::too_many_arguments)]
fn inputs(
    geom: &HandGeometry,
    layer: &HandLayer,
    field: &GridSdf,
    pool: &Pool,
    poses: &Tensor,
    (p, n): (&Tensor, &Tensor),
    (q, m): (&Tensor, &Tensor),
    yaw: &Tensor,
    threshold: f64,
) -> Result<(Tensor, Tensor), RefinerError> {
    let s = poses.size();
    let (b, t) = (s[0], s[1]);
    let v = hand_vertices(layer, &poses.reshape([b * t, 51]))?.view([b, t, -1, 3]);
    let (mask, hand, dist) = correspondence(geom, &v, p, n, field, threshold)?;
    let (c, sn) = (yaw.cos(), yaw.sin());
    let (zero, one) = (c.zeros_like(), c.ones_like());
    let rot = Tensor::stack(&[&c, &(-&sn), &zero, &sn, &c, &zero, &zero, &zero, &one], 1)
        .view([-1, 1, 3, 3]);
    let turn = |x: &Tensor| {
        (rot.matmul(&x.unsqueeze(-1)))
            .squeeze_dim(-1)
            .view(x.size().as_slice())
    };
    let over_t = |x: Tensor| x.unsqueeze(1).expand([-1, t, -1, -1], false);
    let enc = Tensor::cat(
        &[
            over_t(turn(&pool.normalise(p))),
            mask.unsqueeze(-1),
            hand,
            dist.unsqueeze(-1),
            over_t(turn(n)),
        ],
        -1,
    );
    let dec = over_t(Tensor::cat(&[turn(&pool.normalise(q)), turn(m)], -1));
    Ok((enc, dec))
}

/// A field's correspondence error at its points, mm per motion `[B]`: over the points
/// the ground truth marks, |d − d_gt| where `mask` marks the point too, else the
/// threshold (a missed correspondence).
fn field_error(
    mask: &Tensor,
    dist: &Tensor,
    mask_gt: &Tensor,
    dist_gt: &Tensor,
    threshold: f64,
) -> Tensor {
    let miss: Tensor = 1.0 - mask;
    let e: Tensor = ((dist - dist_gt).abs() * mask + miss * threshold) * mask_gt;
    let count = mask_gt
        .sum_dim_intlist(&[1i64, 2][..], false, Kind::Double)
        .clamp_min(1.0);
    e.sum_dim_intlist(&[1i64, 2][..], false, Kind::Double) / count * 1000.0
}

impl Toch {
    /// TOCH's three losses of a prediction against the ground-truth field (`[B, T, N]`
    /// mask and distance, `[B, T, N, 3]` hand points), weighted and summed.
    fn losses(&self, pred: &Prediction, mask: &Tensor, hand: &Tensor, dist: &Tensor) -> Tensor {
        let c = &self.config;
        let kind = pred.mask_logit.kind();
        let dev = pred.mask_logit.device();
        let (mask, hand, dist) = (
            mask.to_kind(kind).to_device(dev),
            hand.to_kind(kind).to_device(dev),
            dist.to_kind(kind).to_device(dev),
        );
        let pos = Tensor::from_slice(&[c.pos_weight])
            .to_kind(kind)
            .to_device(dev);
        let bce = pred.mask_logit.binary_cross_entropy_with_logits::<Tensor>(
            &mask,
            None,
            Some(pos),
            tch::Reduction::Mean,
        );
        let count = mask.sum(kind).clamp_min(1.0);
        let corr = ((&pred.hand - &hand).square() * mask.unsqueeze(-1)).sum(kind) / (&count * 3.0);
        // TOCH's distance weights: a softmax of −|10 d| over each frame's corresponding
        // points, times their number (closer correspondences weigh more).
        let x = (&dist * DIST_SCALE).abs().neg();
        let ex = (&x - x.amax(&[2i64][..], true)).exp();
        let norm = (&ex * &mask)
            .sum_dim_intlist(&[2i64][..], true, kind)
            .clamp_min(1e-12);
        let w = &ex / norm * mask.sum_dim_intlist(&[2i64][..], true, kind);
        let de = ((&pred.dist - &dist) * DIST_SCALE).square() * w * &mask;
        let dl = de.sum(kind) / &count;
        bce + corr * c.corr_weight + dl * c.dist_weight
    }

    /// The input motions of a batch (the straight line from each approach's start to its
    /// perturbed grasp, `toch.window` frames) and their ground truth (the approaches,
    /// retimed).
    fn motions(&self, b: &Batch<'_>) -> Result<(Tensor, Tensor), RefinerError> {
        let w = self.config.window;
        let approaches: Vec<&[[f64; 51]]> = b
            .items
            .iter()
            .map(|&i| {
                b.split
                    .approach
                    .get(i)
                    .filter(|a| a.len() >= 2)
                    .map(|a| &a[..])
                    .ok_or_else(|| {
                        RefinerError::Input(format!(
                            "grasp {i} has no approach of at least 2 poses"
                        ))
                    })
            })
            .collect::<Result<_, _>>()?;
        let gt = retimed(&approaches, w);
        let start = gt.select(1, 0);
        let line = mapping::linear(&start, &b.input.to_kind(Kind::Double), w - 1);
        Ok((line, gt))
    }
}

/// What TOCH's training computes once: the hand's geometry and each object's pool.
pub struct Aux {
    pub geom: HandGeometry,
    pub pool: Pool,
}

impl Learner for Toch {
    type Config = TochConfig;
    type Aux = Aux;
    const NAME: &'static str = "TOCH";
    const FORMAT: &'static str = "tpgp-toch";
    const WEIGHTS: &'static str = "toch.safetensors";
    const SIDECAR: &'static str = "toch.json";
    const VAL_METRIC: &'static str = "correspondence error of the denoised field, mm: over the object points the ground-truth motion's field marks, |predicted − true distance| where the prediction marks the point too, else the threshold (100 mm); input: the straight line to the perturbed grasp (its own field)";
    const USES_APPROACHES: bool = true;

    fn schedule(c: &TochConfig) -> Schedule {
        refiners::schedule_of!(c)
    }
    fn check_config(c: &TochConfig) -> Result<(), (String, String)> {
        refiners::train::check_section(|full| full.toch = c.clone())
    }

    /// The fitting's settings are the planner's, not the network's.
    fn same_training(a: &TochConfig, b: &TochConfig) -> bool {
        let train = |c: &TochConfig| TochConfig {
            coarse_iters: 0,
            coarse_lr: 0.0,
            fine_iters: 0,
            fine_lr: 0.0,
            fit_corr_weight: 0.0,
            smooth_weight: 0.0,
            accel_weight: 0.0,
            prior_weight: 0.0,
            ..c.clone()
        };
        train(a) == train(b)
    }

    fn create(cfg: &TochConfig, layer: &HandLayer) -> Self {
        Toch::new(cfg, layer.num_vertices(), layer.device())
    }

    fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    fn var_store_mut(&mut self) -> &mut nn::VarStore {
        &mut self.vs
    }

    fn aux(&self, layer: &HandLayer, data: &TrainData<'_>) -> Result<Aux, RefinerError> {
        Ok(Aux {
            geom: HandGeometry::new(layer, self.config.canonical_scale)?,
            pool: Pool::new(data.field, self.config.pool)?,
        })
    }

    /// Points, turn and time reversal drawn from tch's generator (seeded per epoch).
    fn loss(&self, aux: &Aux, b: &Batch<'_>) -> Result<Tensor, RefinerError> {
        let c = &self.config;
        let (line, gt) = self.motions(b)?;
        let n = b.items.len() as i64;
        let pool = aux.pool.rows(b.rows);
        let (ne, nd) = (c.points as i64, c.decoder_points as i64);
        let order = Tensor::rand([n, c.pool as i64], (Kind::Double, Device::Cpu)).argsort(1, false);
        let enc = pool.pick(&order.narrow(1, 0, ne));
        let dec = pool.pick(&order.narrow(1, ne, nd));
        let yaw = Tensor::rand([n], (Kind::Double, Device::Cpu)) * (2.0 * std::f64::consts::PI);
        let flip = Tensor::rand([n], (Kind::Double, Device::Cpu)).lt(0.5);
        let (x, cond) = tch::no_grad(|| {
            inputs(
                &aux.geom,
                b.layer,
                b.field,
                &pool,
                &line,
                (&enc.0, &enc.1),
                (&dec.0, &dec.1),
                &yaw,
                c.threshold,
            )
        })?;
        let (mask, hand, dist) = tch::no_grad(|| {
            let v =
                hand_vertices(b.layer, &gt.reshape([-1, 51]))?.view([n, c.window as i64, -1, 3]);
            correspondence(&aux.geom, &v, &dec.0, &dec.1, b.field, c.threshold)
        })?;
        // Time reversal of the chosen windows (input and truth together).
        let rev = |t: &Tensor| {
            let f = flip.view(
                std::iter::once(n)
                    .chain(std::iter::repeat_n(1, t.dim() - 1))
                    .collect::<Vec<_>>()
                    .as_slice(),
            );
            t.flip([1]).where_self(&f, t)
        };
        let pred = self.forward(&rev(&x), &rev(&cond))?;
        Ok(self.losses(&pred, &rev(&mask), &rev(&hand), &rev(&dist)))
    }

    /// Encoder and decoder at the same evenly spaced points, no turn (as the fitting).
    fn val_error(&self, aux: &Aux, b: &Batch<'_>) -> Result<(f64, f64), RefinerError> {
        let c = &self.config;
        let (line, gt) = self.motions(b)?;
        let n = b.items.len() as i64;
        let pool = aux.pool.rows(b.rows);
        let idx = evenly(c.pool, c.points).repeat([n, 1]);
        let (p, nm) = pool.pick(&idx);
        let yaw = Tensor::zeros([n], (Kind::Double, Device::Cpu));
        let (x, cond) = inputs(
            &aux.geom,
            b.layer,
            b.field,
            &pool,
            &line,
            (&p, &nm),
            (&p, &nm),
            &yaw,
            c.threshold,
        )?;
        let v = hand_vertices(b.layer, &gt.reshape([-1, 51]))?.view([n, c.window as i64, -1, 3]);
        let (mask_gt, _, dist_gt) = correspondence(&aux.geom, &v, &p, &nm, b.field, c.threshold)?;
        let pred = self.forward(&x, &cond)?;
        let pm = pred
            .mask_logit
            .gt(0.0)
            .to_kind(Kind::Double)
            .to_device(Device::Cpu);
        let pd = pred.dist.to_kind(Kind::Double).to_device(Device::Cpu);
        let net = field_error(&pm, &pd, &mask_gt, &dist_gt, c.threshold);
        let input = field_error(
            &x.select(-1, 3),
            &x.select(-1, 7),
            &mask_gt,
            &dist_gt,
            c.threshold,
        );
        Ok((
            f64::try_from(net.sum(Kind::Double))?,
            f64::try_from(input.sum(Kind::Double))?,
        ))
    }
}

/// `n` evenly spaced indices of `0..pool`, `[1, n]`.
fn evenly(pool: usize, n: usize) -> Tensor {
    let idx: Vec<i64> = (0..n).map(|k| (k * pool / n.max(1)) as i64).collect();
    Tensor::from_slice(&idx).view([1, -1])
}

/// The pins of one motion: its flattened frame (row × frames + frame), the face and
/// barycentric coordinates of the hand point, the object point it must reach.
#[derive(Debug, Clone, Default)]
pub struct Pins {
    row: Vec<i64>,
    face: Vec<usize>,
    bary: Vec<[f64; 3]>,
    goal: Vec<[f64; 3]>,
}

/// A fit's result: the motions `[B, T + 1, 51]`, per row whether every step was finite,
/// and per row its cost at every step.
pub struct Fitted {
    pub frames: Tensor,
    pub finite: Vec<bool>,
    pub history: Vec<Vec<f64>>,
}

/// A trained TOCH as a planner: the straight line from each start to its target,
/// denoised and fitted (`frames` frames, `planner.frames`). A row whose fit is not
/// finite fails, with the straight line in its place.
pub struct TochPlanner<'a> {
    pub net: &'a Toch,
    pub layer: &'a HandLayer,
    pub geom: HandGeometry,
    pub frames: usize,
    /// The fitting's settings (the run's config, not the checkpoint's).
    pub cfg: &'a TochConfig,
}

/// The pins of a field at points `(p, n)` (`[B, N, 3]`, world): for every frame but the
/// first and every point `marked` (`[B, T, N]` bool), the nearest point of the rest hand
/// to its canonical hand point (`[B, T, N, 3]`) must reach `p + d n` (`d`: `[B, T, N]`).
pub fn pins(
    geom: &HandGeometry,
    marked: &Tensor,
    hand: &Tensor,
    dist: &Tensor,
    (p, n): (&Tensor, &Tensor),
) -> Result<Vec<Pins>, RefinerError> {
    let s = marked.size();
    let (b, t1, np) = (s[0] as usize, s[1] as usize, s[2] as usize);
    let marked = Vec::<bool>::try_from(marked.to_device(Device::Cpu).reshape([-1]))?;
    let hand = field::triples(hand)?;
    let dist = Vec::<f64>::try_from(
        dist.to_kind(Kind::Double)
            .to_device(Device::Cpu)
            .reshape([-1]),
    )?;
    let (ps, ns) = (field::triples(p)?, field::triples(n)?);
    if hand.len() != marked.len()
        || dist.len() != marked.len()
        || ps.len() != b * np
        || ns.len() != b * np
    {
        return Err(RefinerError::Input(format!(
            "pins take [B, T, N] marks and distances, [B, T, N, 3] hand points and [B, N, 3] points and normals; got {s:?}"
        )));
    }
    Ok((0..b)
        .map(|r| {
            let chosen: Vec<(usize, usize)> = (1..t1)
                .flat_map(|f| (0..np).map(move |i| (f, i)))
                .filter(|&(f, i)| {
                    let k = (r * t1 + f) * np + i;
                    marked[k] && dist[k].is_finite() && hand[k].iter().all(|x| x.is_finite())
                })
                .collect();
            let nearest: Vec<(usize, [f64; 3])> = chosen
                .par_iter()
                .map(|&(f, i)| geom.nearest(hand[(r * t1 + f) * np + i]))
                .collect();
            let mut pins = Pins::default();
            for (&(f, i), &(face, w)) in chosen.iter().zip(&nearest) {
                let d = dist[(r * t1 + f) * np + i];
                let (o, n) = (ps[r * np + i], ns[r * np + i]);
                pins.row.push((r * t1 + f) as i64);
                pins.face.push(face);
                pins.bary.push(w);
                pins.goal.push([0, 1, 2].map(|k| o[k] + d * n[k]));
            }
            pins
        })
        .collect())
}

impl TochPlanner<'_> {
    /// The pins of motions `line` (`[B, T + 1, 51]`): the denoised field of each frame
    /// but the first, at the marked points.
    fn denoised_pins(&self, field: &GridSdf, line: &Tensor) -> Result<Vec<Pins>, RefinerError> {
        let _g = tch::no_grad_guard();
        let c = &self.net.config;
        let b = line.size()[0];
        let pool = Pool::new(field, c.pool)?;
        let idx = evenly(c.pool, c.points).repeat([b, 1]);
        let (p, nm) = pool.pick(&idx);
        let yaw = Tensor::zeros([b], (Kind::Double, Device::Cpu));
        let (x, cond) = inputs(
            &self.geom,
            self.layer,
            field,
            &pool,
            line,
            (&p, &nm),
            (&p, &nm),
            &yaw,
            c.threshold,
        )?;
        let pred = self.net.forward(&x, &cond)?;
        pins(
            &self.geom,
            &pred.mask_logit.gt(0.0),
            &pred.hand,
            &pred.dist,
            (&p, &nm),
        )
    }

    /// Fits motions to their pins from `line` (`[B, T + 1, 51]`, the layer's kind);
    /// frame 0 is held. Returns the motions, per row whether every step was finite, and
    /// per row the fitting cost at every step.
    pub fn fit(&self, line: &Tensor, pins: &[Pins]) -> Result<Fitted, RefinerError> {
        let cfg = self.cfg;
        let s = line.size();
        let (b, t1) = (s[0], s[1]);
        let (kind, dev) = (self.layer.kind(), self.layer.device());
        let v = self.layer.num_vertices();
        // The pins as one index set over the flattened [B·(T+1)·V] vertices.
        let (mut corner, mut bary, mut goal, mut weight, mut owner) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (r, p) in pins.iter().enumerate() {
            let m = p.row.len().max(1) as f64;
            for j in 0..p.row.len() {
                let face = self.geom.faces[p.face[j]];
                for k in 0..3 {
                    corner.push(p.row[j] * v + face[k] as i64);
                }
                bary.extend_from_slice(&p.bary[j]);
                goal.extend_from_slice(&p.goal[j]);
                weight.push(1.0 / (3.0 * m));
                owner.push(r as i64);
            }
        }
        let m = weight.len() as i64;
        let to = |x: Tensor| x.to_kind(kind).to_device(dev);
        let corner = Tensor::from_slice(&corner).to_device(dev);
        let bary = to(Tensor::from_slice(&bary).view([m, 3, 1]));
        let goal = to(Tensor::from_slice(&goal).view([m, 3]));
        let weight = to(Tensor::from_slice(&weight).view([m, 1]));
        let owner = Tensor::from_slice(&owner).to_device(dev);
        let start = line.select(1, 0).unsqueeze(1).to_kind(kind).to_device(dev);
        let mut x = line.narrow(1, 1, t1 - 1).to_kind(kind).to_device(dev);
        let mut ok = vec![true; b as usize];
        let mut history = vec![Vec::new(); b as usize];
        let on = Tensor::ones([b], (Kind::Bool, dev));
        let wrist = Tensor::cat(
            &[
                Tensor::ones([6], (kind, dev)),
                Tensor::zeros([45], (kind, dev)),
            ],
            0,
        );
        let stages = [
            (cfg.coarse_iters, cfg.coarse_lr, Some(&wrist)),
            (cfg.fine_iters, cfg.fine_lr, None),
        ];
        for (iters, lr, only) in stages {
            let mut adam = tensors::Adam::new(&x, lr);
            for it in 0..iters {
                // TOCH's fine stage halves its rate halfway (StepLR over its 2000 steps).
                if only.is_none() && it == iters / 2 {
                    adam.set_lr(lr / 2.0);
                }
                let xv = x.detach().set_requires_grad(true);
                let poses = Tensor::cat(&[&start, &xv], 1);
                let out = self.layer.forward_pose(&poses.reshape([b * t1, 51]))?;
                let loss = self.costs(
                    &out,
                    &poses,
                    (&corner, &bary, &goal, &weight, &owner),
                    b,
                    t1,
                );
                let total = loss.sum(kind);
                let g = Tensor::run_backward(&[&total], &[&xv], false, false)
                    .pop()
                    .ok_or_else(|| RefinerError::Input("no gradient of TOCH's fitting".into()))?;
                let _ng = tch::no_grad_guard();
                let g = match only {
                    Some(w) => g * w,
                    None => g,
                };
                let finite = Vec::<bool>::try_from(
                    loss.isfinite()
                        .logical_and(&g.isfinite().all_dim(-1, false).all_dim(-1, false))
                        .to_device(Device::Cpu),
                )?;
                for (o, f) in ok.iter_mut().zip(&finite) {
                    *o &= *f;
                }
                let costs =
                    Vec::<f64>::try_from(loss.to_kind(Kind::Double).to_device(Device::Cpu))?;
                for (h, c) in history.iter_mut().zip(costs) {
                    h.push(c);
                }
                let active = Tensor::from_slice(&ok).to_device(dev).logical_and(&on);
                let g = g.nan_to_num(0.0, 0.0, 0.0);
                x = adam.step(&x, &g, &active);
            }
        }
        Ok(Fitted {
            frames: Tensor::cat(&[&start, &x], 1),
            finite: ok,
            history,
        })
    }

    /// Each motion's fitting cost `[B]` (TOCH's terms, each a mean over its motion).
    fn costs(
        &self,
        out: &mano::HandOutput,
        poses: &Tensor,
        (corner, bary, goal, weight, owner): (&Tensor, &Tensor, &Tensor, &Tensor, &Tensor),
        b: i64,
        t1: i64,
    ) -> Tensor {
        let cfg = self.cfg;
        let kind = poses.kind();
        let flat = out.vertices.reshape([-1, 3]);
        let m = weight.size()[0];
        let pinned = (flat.index_select(0, corner).view([m, 3, 3]) * bary).sum_dim_intlist(
            &[1i64][..],
            false,
            kind,
        );
        let per = ((pinned - goal).square() * weight).sum_dim_intlist(&[1i64][..], false, kind);
        let corr = Tensor::zeros([b], (kind, poses.device())).index_add(0, owner, &per);
        let fingers = poses.narrow(2, 6, 45);
        let smooth = (fingers.narrow(1, 1, t1 - 1) - fingers.narrow(1, 0, t1 - 1))
            .square()
            .mean_dim(&[1i64, 2][..], false, kind);
        let j = out.joints.view([b, t1, 16, 3]);
        let accel = if t1 >= 3 {
            (j.narrow(1, 2, t1 - 2) - j.narrow(1, 1, t1 - 2) * 2.0 + j.narrow(1, 0, t1 - 2))
                .square()
                .sum_dim_intlist(&[-1i64][..], false, kind)
                .mean_dim(&[1i64, 2][..], false, kind)
        } else {
            Tensor::zeros([b], (kind, poses.device()))
        };
        let prior = fingers.square().mean_dim(&[1i64, 2][..], false, kind);
        corr * cfg.fit_corr_weight
            + smooth * cfg.smooth_weight
            + accel * cfg.accel_weight
            + prior * cfg.prior_weight
    }
}

impl TrajectoryPlanner for TochPlanner<'_> {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        check_problem(field, start, target)?;
        let clock = Instant::now();
        let kind = self.layer.kind();
        let line = mapping::linear(
            &start.to_kind(kind).to_device(self.layer.device()),
            &target.to_kind(kind).to_device(self.layer.device()),
            self.frames,
        );
        let pins = self.denoised_pins(field, &line)?;
        let Fitted {
            frames: fitted,
            finite: ok,
            history,
        } = self.fit(&line, &pins)?;
        let fitted = fitted.to_kind(start.kind()).to_device(start.device());
        let (frames, status) =
            crate::keep_finite(&fitted, &ok, start, target, self.frames, "TOCH's fitting");
        let last = frames.select(1, self.frames as i64);
        Ok(Plan {
            frames,
            target: last,
            history,
            status,
            seconds: clock.elapsed().as_secs_f64(),
        })
    }
}
