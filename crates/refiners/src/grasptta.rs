//! GraspTTA (Jiang et al., ICCV 2021), reimplemented on this hand layer: ContactNet and
//! the test-time adaptation of a grasp to it. GraspTTA's generator (a CVAE) is not
//! needed: the input is the benchmark's noisy target.
//!
//! **ContactNet** predicts the contact map a grasp should make on the object's surface
//! points from those points and the current hand. As GraspTTA's `pointnet_reg`: the
//! object points `[N, 3]` and hand vertices `[V, 3]` (both relative to the object's
//! grid centre) are stacked, a layer mixing along the point axis (`V + N → N`, BN, ReLU)
//! fuses them into `N` points, a PointNet (per-point 3 → 64 → 128 → G with BN, max-pooled
//! to a global feature; no transform nets) gives each point its 64-wide feature and the
//! global one, and a per-point head (BN, ReLU; GraspTTA 512 → 256 → 128, here G/2 → G/4
//! → G/8) ends in a sigmoid. Trained on perturbed ground-truth grasps to give the ground
//! truth's contact map (mean squared error).
//!
//! **The adaptation** moves the hand parameters by SGD with momentum on
//! `1 · contact + 1 · consistency + 7 · penetration` ([`tta_terms`]), the target contact
//! map predicted afresh from the current hand at every step and divided by its maximum,
//! as GraspTTA's `gen_diverse_grasp` does.
//!
//! Ours, besides the sizes: each sample's terms are summed over the batch (GraspTTA adapts
//! one grasp at a time; a batch mean would shrink every sample's step by the batch
//! size), and the shape parameters stay fixed (the benchmark's hand has one shape).

use mano::{Finger, HandLayer, HandModel};
use sdf::GridSdf;
use tch::nn::{self, Module, ModuleT};
use tch::{Device, Kind, Tensor};
use tpgp_config::GraspttaConfig;
use tpgp_opt::{GraspRefiner, PlanError, Refined};

use crate::RefinerError;
use crate::train::{Batch, Learner, Schedule, TrainData, hand_vertices};

pub const WEIGHTS: &str = "contactnet.safetensors";
pub const SIDECAR: &str = "contactnet.json";
/// GraspTTA's object point count: its sums over points are taken at this many.
const GRASPTTA_POINTS: f64 = 3000.0;
/// Object points within this distance of the hand pull on its contact vertices
/// (GraspTTA 2 cm).
const CONTACT_RANGE: f64 = 0.02;
/// The weights inside GraspTTA's `TTT_loss`: penetration 120 · Σ d², consistency
/// 1e-4 · Σ (c − ĉ)², contact 2.5 · 3000 · mean d².
const PENETRATION_SCALE: f64 = 120.0;
const CONSISTENCY_SCALE: f64 = 1e-4;
const CONTACT_SCALE: f64 = 2.5 * 3000.0;
/// The spacing the object's surface points are thinned to before sampling (metres).
const SURFACE_SPACING: f64 = 0.002;
/// Palm vertices within this distance of the rest palm centre count as contact
/// vertices (metres; GraspTTA's eight palm vertices lie within about 2 cm).
const PALM_RADIUS: f64 = 0.02;

/// GraspTTA's pseudo contact map of distances `d` (metres): 1 − 2 (σ(2 · 100 d) − 0.5),
/// 1 at contact, ≈ 0.01 at 3 cm.
pub fn pseudo_cmap(d: &Tensor) -> Tensor {
    1.0 - ((d * 200.0).sigmoid() - 0.5) * 2.0
}

/// `n` surface points of each row's object, `[B, n, 3]` in `kind`: the grid's zero level
/// set ([`GridSdf::surface_points`], thinned to `SURFACE_SPACING`) sampled at evenly
/// spaced indices (repeated in order when the surface has fewer). Deterministic.
pub fn object_points(field: &GridSdf, n: usize, kind: Kind) -> Result<Tensor, RefinerError> {
    let far = ([-1e3; 3], [1e3; 3]);
    let mut flat = Vec::with_capacity(field.batch() as usize * n * 3);
    for i in 0..field.batch() as usize {
        let all = field.surface_points(i, far, SURFACE_SPACING)?;
        if all.is_empty() {
            return Err(RefinerError::Input(format!(
                "row {i}'s grid has no surface points: its object lies outside it"
            )));
        }
        for k in 0..n {
            let j = if all.len() >= n {
                k * all.len() / n
            } else {
                k % all.len()
            };
            flat.extend_from_slice(&all[j]);
        }
    }
    Ok(Tensor::from_slice(&flat)
        .view([field.batch(), n as i64, 3])
        .to_kind(kind))
}

/// Each row's grid-box centre `[B, 1, 3]`.
fn centres(field: &GridSdf, kind: Kind, device: Device) -> Tensor {
    crate::refinenet::centres(field, kind, device).unsqueeze(1)
}

/// For each point of `a` (`[B, N, 3]`) the index of its nearest point of `b`
/// (`[B, M, 3]`), `[B, N]` (no gradient).
pub(crate) fn nearest(a: &Tensor, b: &Tensor) -> Tensor {
    let _g = tch::no_grad_guard();
    let d2 = a.square().sum_dim_intlist(&[-1i64][..], true, a.kind())
        + b.square()
            .sum_dim_intlist(&[-1i64][..], false, b.kind())
            .unsqueeze(1)
        - a.matmul(&b.transpose(1, 2)) * 2.0;
    d2.argmin(-1, false)
}

/// Rows `idx` (`[B, N]`) of `x` (`[B, M, C]`) → `[B, N, C]`.
pub(crate) fn gather_rows(x: &Tensor, idx: &Tensor) -> Tensor {
    let c = x.size()[2];
    x.gather(1, &idx.unsqueeze(-1).expand([-1, -1, c], false), false)
}

/// GraspTTA's three terms per sample (`[B]` each, unweighted by the 1 / 1 / 7 of the
/// total) of hand vertices `v` (`[B, V, 3]`) with outward normals `normals`, against
/// object points `o` (`[B, N, 3]`) and a target contact map `target` (`[B, N]`);
/// `contact` indexes the hand's contact vertices. With `d` an object point's distance
/// to the nearest hand vertex and `d_c` to the nearest contact vertex:
/// - contact = 2.5 · 3000 · mean of d_c² over the points with d < 2 cm (0 when none);
/// - consistency = 1e-4 · Σ (c(d) − target)² · 3000 / N, c the [`pseudo_cmap`];
/// - penetration = 120 · Σ d² over the points inside the hand (the vector to their
///   nearest vertex along its outward normal) · 3000 / N.
pub fn tta_terms(
    v: &Tensor,
    normals: &Tensor,
    o: &Tensor,
    target: &Tensor,
    contact: &Tensor,
) -> [Tensor; 3] {
    let kind = v.kind();
    let per_point = GRASPTTA_POINTS / o.size()[1] as f64;
    let idx = nearest(o, v);
    let to_hand = gather_rows(v, &idx) - o;
    let d2 = to_hand.square().sum_dim_intlist(&[-1i64][..], false, kind);
    let inside = tch::no_grad(|| {
        (&to_hand * gather_rows(normals, &idx))
            .sum_dim_intlist(&[-1i64][..], false, kind)
            .gt(0.0)
            .to_kind(kind)
    });
    let sum = |x: &Tensor| x.sum_dim_intlist(&[-1i64][..], false, kind);
    let penetration = sum(&(&d2 * inside)) * (PENETRATION_SCALE * per_point);
    // The 1e-12 keeps the root's gradient finite where a point sits on a vertex.
    let c = pseudo_cmap(&(&d2 + 1e-12).sqrt());
    let consistency = sum(&(c - target).square()) * (CONSISTENCY_SCALE * per_point);
    let vc = v.index_select(1, contact);
    let near = tch::no_grad(|| d2.lt(CONTACT_RANGE * CONTACT_RANGE).to_kind(kind));
    let dc2 = (gather_rows(&vc, &nearest(o, &vc)) - o)
        .square()
        .sum_dim_intlist(&[-1i64][..], false, kind);
    let contact = sum(&(dc2 * &near)) / sum(&near).clamp_min(1.0) * CONTACT_SCALE;
    [contact, consistency, penetration]
}

/// One per-point layer with BatchNorm over its channels (`[B, N, C]` layout).
struct PointLayer {
    fc: nn::Linear,
    bn: nn::BatchNorm,
}

impl PointLayer {
    fn new(p: nn::Path<'_>, fin: i64, fout: i64) -> Self {
        Self {
            fc: nn::linear(&p / "fc", fin, fout, Default::default()),
            bn: nn::batch_norm1d(&p / "bn", fout, Default::default()),
        }
    }

    /// BN(fc x), ReLU'd when `relu`.
    fn forward(&self, x: &Tensor, train: bool, relu: bool) -> Tensor {
        let y = self
            .bn
            .forward_t(&self.fc.forward(x).transpose(1, 2), train)
            .transpose(1, 2);
        if relu { y.relu() } else { y }
    }
}

/// ContactNet (a VarStore that also holds the BatchNorm statistics).
pub struct ContactNet {
    pub vs: nn::VarStore,
    pub points: i64,
    pub vertices: i64,
    pub config: GraspttaConfig,
    fuse: nn::Linear,
    bn_fuse: nn::BatchNorm,
    encoder: [PointLayer; 3],
    head: [PointLayer; 3],
    out: nn::Linear,
}

impl ContactNet {
    /// A freshly initialised network for a hand of `vertices` vertices (weights from
    /// tch's generator: seed it first).
    pub fn new(cfg: &GraspttaConfig, vertices: i64, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        let n = cfg.points as i64;
        let g = cfg.global as i64;
        let (h1, h2, h3) = ((g / 2).max(1), (g / 4).max(1), (g / 8).max(1));
        Self {
            fuse: nn::linear(&p / "fuse", n + vertices, n, Default::default()),
            bn_fuse: nn::batch_norm1d(&p / "bn_fuse", n, Default::default()),
            encoder: [
                PointLayer::new(&p / "enc1", 3, 64),
                PointLayer::new(&p / "enc2", 64, 128),
                PointLayer::new(&p / "enc3", 128, g),
            ],
            head: [
                PointLayer::new(&p / "head1", 64 + g, h1),
                PointLayer::new(&p / "head2", h1, h2),
                PointLayer::new(&p / "head3", h2, h3),
            ],
            out: nn::linear(&p / "out", h3, 1, Default::default()),
            vs,
            points: n,
            vertices,
            config: cfg.clone(),
        }
    }

    /// The predicted contact map `[B, N]` in [0, 1] of object points `o` (`[B, N, 3]`)
    /// and hand vertices `v` (`[B, V, 3]`), both relative to the object's centre.
    pub fn forward(&self, o: &Tensor, v: &Tensor, train: bool) -> Result<Tensor, RefinerError> {
        let (b, n) = (o.size()[0], o.size()[1]);
        if o.size() != [b, self.points, 3] || v.size() != [b, self.vertices, 3] {
            return Err(RefinerError::Input(format!(
                "ContactNet takes [B, {}, 3] object points and [B, {}, 3] hand vertices; got {:?} and {:?}",
                self.points,
                self.vertices,
                o.size(),
                v.size()
            )));
        }
        // Mixing along the point axis: [B, 3, N + V] → [B, 3, N] → BN over the N points.
        let x = Tensor::cat(&[o, v], 1).transpose(1, 2);
        let x = self
            .bn_fuse
            .forward_t(&self.fuse.forward(&x).transpose(1, 2), train)
            .relu();
        let local = self.encoder[0].forward(&x, train, true);
        let h = self.encoder[1].forward(&local, train, true);
        let global = self.encoder[2]
            .forward(&h, train, false)
            .amax(&[1i64][..], true)
            .expand([b, n, -1], false);
        let mut y = Tensor::cat(&[local, global], 2);
        for l in &self.head {
            y = l.forward(&y, train, true);
        }
        Ok(self.out.forward(&y).squeeze_dim(-1).sigmoid())
    }

    /// The prediction for hand vertices in world coordinates on `field`'s rows.
    fn predict(
        &self,
        o: &Tensor,
        centre: &Tensor,
        v: &Tensor,
        train: bool,
    ) -> Result<Tensor, RefinerError> {
        self.forward(&(o - centre), &(v - centre), train)
    }
}

/// The ground-truth contact maps `[B, N]` of hands `v` on object points `o`.
fn true_cmap(o: &Tensor, v: &Tensor) -> Tensor {
    let _g = tch::no_grad_guard();
    let d2 = (gather_rows(v, &nearest(o, v)) - o)
        .square()
        .sum_dim_intlist(&[-1i64][..], false, o.kind());
    pseudo_cmap(&d2.sqrt())
}

/// The training objects' surface points, one row per object of the training field.
pub struct Points {
    pub points: Tensor,
    pub centres: Tensor,
}

impl Points {
    fn rows(&self, rows: &[i64]) -> (Tensor, Tensor) {
        let idx = Tensor::from_slice(rows).to_device(self.points.device());
        (
            self.points.index_select(0, &idx),
            self.centres.index_select(0, &idx),
        )
    }
}

impl Learner for ContactNet {
    type Config = GraspttaConfig;
    type Aux = Points;
    const NAME: &'static str = "ContactNet";
    const FORMAT: &'static str = "tpgp-contactnet";
    const WEIGHTS: &'static str = WEIGHTS;
    const SIDECAR: &'static str = SIDECAR;
    const VAL_METRIC: &'static str =
        "mean squared error of the contact map against the ground truth's, per object point";

    fn schedule(cfg: &GraspttaConfig) -> Schedule {
        crate::train::schedule_of!(cfg)
    }
    fn check_config(cfg: &GraspttaConfig) -> Result<(), (String, String)> {
        crate::train::check_section(|c| c.grasptta = cfg.clone())
    }

    /// The adaptation's settings do not change the network.
    fn same_training(a: &GraspttaConfig, b: &GraspttaConfig) -> bool {
        let train = |c: &GraspttaConfig| GraspttaConfig {
            tta_iters: 0,
            tta_lr: 0.0,
            tta_momentum: 0.0,
            weights: [0.0; 3],
            ..c.clone()
        };
        train(a) == train(b)
    }

    fn create(cfg: &GraspttaConfig, layer: &HandLayer) -> Self {
        ContactNet::new(cfg, layer.num_vertices(), layer.device())
    }

    fn var_store(&self) -> &tch::nn::VarStore {
        &self.vs
    }

    fn var_store_mut(&mut self) -> &mut tch::nn::VarStore {
        &mut self.vs
    }

    fn aux(&self, layer: &HandLayer, data: &TrainData<'_>) -> Result<Points, RefinerError> {
        Ok(Points {
            points: object_points(data.field, self.points as usize, layer.kind())?
                .to_device(layer.device()),
            centres: centres(data.field, layer.kind(), layer.device()),
        })
    }

    fn loss(&self, aux: &Points, b: &Batch<'_>) -> Result<Tensor, RefinerError> {
        let (o, c) = aux.rows(b.rows);
        let target = true_cmap(&o, &hand_vertices(b.layer, b.gt)?);
        let v = tch::no_grad(|| hand_vertices(b.layer, b.input))?;
        let pred = self.predict(&o, &c, &v, true)?;
        Ok((pred - target).square().mean(o.kind()))
    }

    fn val_error(&self, aux: &Points, b: &Batch<'_>) -> Result<(f64, f64), RefinerError> {
        let (o, c) = aux.rows(b.rows);
        let target = true_cmap(&o, &hand_vertices(b.layer, b.gt)?);
        let v = hand_vertices(b.layer, b.input)?;
        let err = |x: Tensor| -> Result<f64, RefinerError> {
            Ok(f64::try_from(
                (x - &target)
                    .square()
                    .mean_dim(&[1i64][..], false, Kind::Double)
                    .sum(Kind::Double),
            )?)
        };
        Ok((
            err(self.predict(&o, &c, &v, false)?)?,
            err(true_cmap(&o, &v))?,
        ))
    }
}

/// The hand's contact vertices for GraspTTA's contact term: the palmar side of all five
/// fingers and the middle of the palm ([`HandModel::palm_contact_vertices`]), `[K]`.
pub fn contact_vertices(model: &HandModel) -> Tensor {
    let mut ids: Vec<i64> = model
        .palmar_vertices(&Finger::ALL, false)
        .into_iter()
        .chain(model.palm_contact_vertices(PALM_RADIUS))
        .map(i64::from)
        .collect();
    ids.sort_unstable();
    ids.dedup();
    Tensor::from_slice(&ids)
}

/// A trained ContactNet and GraspTTA's adaptation as a [`GraspRefiner`].
pub struct Tta<'a> {
    pub net: &'a ContactNet,
    pub layer: &'a HandLayer,
    /// [`contact_vertices`] on the layer's device.
    pub contact: Tensor,
    /// The adaptation's settings (`tta_*`, `weights`; the run's config, not the
    /// checkpoint's).
    pub cfg: &'a GraspttaConfig,
}

impl Tta<'_> {
    /// Adapts targets `[b, 51]` (the layer's kind) on `field`'s rows: the parameters
    /// after the last step (a diverged row is not finite).
    fn adapt(&self, field: &GridSdf, target: &Tensor) -> Result<Tensor, RefinerError> {
        let cfg = self.cfg;
        let kind = self.layer.kind();
        let device = self.layer.device();
        let o = object_points(field, self.net.points as usize, kind)?.to_device(device);
        let centre = centres(field, kind, device);
        let w = cfg.weights;
        let mut p = target.detach().copy().set_requires_grad(true);
        let mut buf: Option<Tensor> = None;
        for _ in 0..cfg.tta_iters {
            let v = self.layer.forward_pose(&p)?.vertices;
            let predicted = tch::no_grad(|| -> Result<Tensor, RefinerError> {
                let c = self.net.predict(&o, &centre, &v, false)?;
                Ok(&c / c.amax(&[1i64][..], true).clamp_min(1e-6))
            })?;
            let normals = tch::no_grad(|| self.layer.vertex_normals(&v));
            let [contact, consistency, penetration] =
                tta_terms(&v, &normals, &o, &predicted, &self.contact);
            let total = (contact * w[0] + consistency * w[1] + penetration * w[2]).sum(kind);
            total.backward();
            let g = p.grad();
            let _ng = tch::no_grad_guard();
            // PyTorch's SGD with momentum: b = μ b + g (b = g at the first step), p −= lr b.
            let step = match buf.take() {
                Some(b) => b * cfg.tta_momentum + &g,
                None => g,
            };
            p = (p.detach() - &step * cfg.tta_lr).set_requires_grad(true);
            buf = Some(step);
        }
        Ok(p.detach())
    }
}

impl GraspRefiner for Tta<'_> {
    fn refine(&self, field: &GridSdf, target: &Tensor) -> Result<Refined, PlanError> {
        crate::refine_in_chunks(
            self.layer,
            field,
            target,
            crate::CHUNK_ROWS,
            ("GraspTTA's adaptation", "grasptta.tta_lr"),
            |f, t| self.adapt(f, t),
        )
    }
}
