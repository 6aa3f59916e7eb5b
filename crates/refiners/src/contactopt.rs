//! ContactOpt (Grady et al., CVPR 2021), reimplemented on this hand layer: DeepContact
//! and the optimisation of a grasp towards the contact it predicts.
//!
//! **The contact model** ([`contact_maps`]) is ContactOpt's capsules on the object: each
//! object point carries a capsule along its outward normal (from 0.5 mm outside to
//! 1 mm inside, radius 1 mm); an object point's contact is that of its nearest hand
//! vertex against its capsule, a hand vertex's that of itself against the capsule of
//! its nearest object point, with contact = clamp(1 / (s + 1e-4), 0, 1) of the distance
//! s to the capsule's axis in radii (1 inside the capsule, 0.1 at ten radii).
//!
//! **DeepContact** ([`DeepContact`]) is ContactOpt's PointNet++ (PyTorch Geometric's
//! segmentation network): the hand's vertices and the object's points in one cloud,
//! each with ContactOpt's 25 features ([`features`]), two set-abstraction levels
//! (farthest-point sampling of 20 % then 25 % of the points, neighbours within 10 and
//! 20 cm pooled by max after a shared MLP), a global level, three feature-propagation
//! levels (inverse-square-distance interpolation from the 1 / 3 / 3 nearest coarser
//! points) and a per-point head with dropout to 10 contact bins. The cloud is moved to
//! ContactOpt's frame first: the object's centroid at the origin, the hand's centroid
//! on +x, a random roll about x in training (ours at inference: the roll that puts
//! world +z in the xy-plane's upper half, so that a refinement is deterministic).
//! Trained on perturbed ground-truth grasps to give the ground truth's contact bins,
//! by class-weighted NLL on the hand and the object.
//!
//! **The optimisation** ([`ContactOpt`]) predicts the target contact once from the
//! input grasp, then moves the hand by Adam with AMSGrad (250 steps, lr 0.01) on
//! 15 pose PCA coefficients, the global rotation (added to its axis-angle) and the
//! translation (scaled by 0.3) to minimise the asymmetric L1 contact loss
//! (missing contact counts 1 + 2 times; hand 2, object 1) plus 600 · mean over hand
//! vertices of ReLU(−signed distance − 2 mm), from 8 restarts whose lowest final loss
//! wins.
//!
//! Ours, besides the sizes (config `[contactopt]`): the ground-truth contact is the
//! capsule model's on the ground-truth grasp (ContactPose's is thermal imaging, which a
//! synthetic benchmark does not have); the penetration term reads the object's signed
//! distance field instead of the nearest sampled point along its normal; the PCA basis
//! is fit to the train split's finger poses (MANO's comes from its scans; the open
//! hand has none) and saved with the weights; the bins' class weights are the inverse
//! of their frequency in the train split (ContactOpt's file is ContactPose's); a ball's
//! neighbours beyond the limit are the first by index, as PyTorch Geometric's, and a
//! ball with fewer repeats its first (max pooling is unchanged by it).

use hposer::rotation::matrix_to_axis_angle;
use mano::HandLayer;
use mano::layer::rodrigues;
use sdf::GridSdf;
use tch::nn::{self, Module, ModuleT};
use tch::{Device, Kind, Reduction, Tensor};
use tpgp_config::ContactoptConfig;
use tpgp_opt::{GraspRefiner, PlanError, Refined};
use util::SplitMix;

use crate::RefinerError;
use crate::grasptta::{gather_rows, object_points};
use crate::train::{Batch, Learner, Schedule, TrainData, hand_vertices};

pub const WEIGHTS: &str = "deepcontact.safetensors";
pub const SIDECAR: &str = "deepcontact.json";
/// DeepContact's contact bins.
pub const BINS: i64 = 10;
/// The hand's keypoints whose distances are features (manopth's 21).
const KEYPOINTS: i64 = 21;
/// ContactOpt's per-point features: a hand flag, the dot of the point's normal with the
/// vector from the other cloud's centroid, the distance to the other cloud's nearest
/// point and that vector along the point's normal, the distances to the keypoints.
pub const FEATURES: i64 = 4 + KEYPOINTS;
/// The capsules on the object points: axis from 0.5 mm outside to 1 mm inside along the
/// normal, radius 1 mm (ContactOpt's Perturbed-ContactPose settings).
pub const CAPSULE_TOP: f64 = 0.0005;
pub const CAPSULE_BOTTOM: f64 = -0.001;
pub const CAPSULE_RADIUS: f64 = 0.001;
/// Penetration up to this depth is free (ContactOpt 2 mm, for the hand's soft tissue).
pub const ALLOWED_PENETRATION: f64 = 0.002;
/// The translation's step is scaled by this (ContactOpt's `w_opt_trans`).
const TRANSL_SCALE: f64 = 0.3;
/// Pose PCA coefficients optimised (ContactOpt's `ncomps`).
pub const PCA: i64 = 15;
/// Set abstraction: the fraction of points kept as centres and the ball radius
/// (metres), per level (ContactOpt's `Net`).
const SA: [(f64, f64); 2] = [(0.2, 0.1), (0.25, 0.2)];
/// Adam's constants (PyTorch's defaults, as ContactOpt's).
const BETAS: (f64, f64) = (0.9, 0.999);
const EPS: f64 = 1e-8;

/// Contact of query points `q` against capsules on points `c` with unit normals `n`
/// (all `[..., 3]`), ContactOpt's `sdf_to_contact` of the distance to the axis.
pub fn capsule_contact(q: &Tensor, c: &Tensor, n: &Tensor) -> Tensor {
    let kind = q.kind();
    let top = c + n * CAPSULE_TOP;
    let axis = n * (CAPSULE_BOTTOM - CAPSULE_TOP);
    let rel = q - &top;
    let len2 = (CAPSULE_BOTTOM - CAPSULE_TOP).powi(2);
    let h = ((&rel * &axis).sum_dim_intlist(&[-1i64][..], false, kind) / len2).clamp(0.0, 1.0);
    // The 1e-18 keeps the root's gradient finite on the axis itself.
    let off = (rel - axis * h.unsqueeze(-1))
        .square()
        .sum_dim_intlist(&[-1i64][..], false, kind);
    let s = (off + 1e-18).sqrt() / CAPSULE_RADIUS;
    (s + 1e-4).reciprocal().clamp(0.0, 1.0)
}

/// SIMD lanes of the nearest-point search.
const LANES: usize = 8;

/// Each row of `a` (`[B, N, 3]`)'s nearest point of `b` (`[B, M, 3]`) and each of `b`'s
/// of `a`: `([B, N], [B, M])` indices (no gradient; the first of equals). One pass over
/// the exact squared distances in f32 finds both, lane-wise so that it vectorises, the
/// batch rows in parallel — libtorch's batched matmul with an inner size of 3 took
/// twenty times longer, and it is most of ContactOpt's step.
fn nearest_both(a: &Tensor, b: &Tensor) -> Result<(Tensor, Tensor), RefinerError> {
    use rayon::prelude::*;
    let (sa, sb) = (a.size(), b.size());
    let (rows, n, m) = (sa[0] as usize, sa[1] as usize, sb[1] as usize);
    let flat = |t: &Tensor| -> Result<Vec<f32>, RefinerError> {
        Ok(Vec::try_from(
            t.detach()
                .to_kind(Kind::Float)
                .to_device(Device::Cpu)
                .contiguous()
                .reshape([-1]),
        )?)
    };
    let (av, bv) = (flat(a)?, flat(b)?);
    // b's coordinates by axis, padded to whole lanes with points that never win.
    let mp = m.div_ceil(LANES) * LANES;
    let found: Vec<(Vec<i64>, Vec<i64>)> = (0..rows)
        .into_par_iter()
        .map(|r| {
            let (pa, pb) = (
                &av[r * n * 3..(r + 1) * n * 3],
                &bv[r * m * 3..(r + 1) * m * 3],
            );
            let mut axes = [vec![f32::MAX; mp], vec![f32::MAX; mp], vec![f32::MAX; mp]];
            for (j, p) in pb.chunks_exact(3).enumerate() {
                for k in 0..3 {
                    axes[k][j] = p[k];
                }
            }
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2, checked just above.
                return unsafe { scan_avx2(pa, &axes, m) };
            }
            scan(pa, &axes, m)
        })
        .collect();
    let (mut ab, mut ba) = (Vec::with_capacity(rows * n), Vec::with_capacity(rows * m));
    for (x, y) in found {
        ab.extend(x);
        ba.extend(y);
    }
    let dev = a.device();
    Ok((
        Tensor::from_slice(&ab)
            .view([rows as i64, n as i64])
            .to_device(dev),
        Tensor::from_slice(&ba)
            .view([rows as i64, m as i64])
            .to_device(dev),
    ))
}

/// [`nearest_both`] of one row: points `pa` (`[N × 3]`) against `axes` (b's x, y and z,
/// padded to whole lanes), the first `m` of them real.
#[inline(always)]
fn scan(pa: &[f32], axes: &[Vec<f32>; 3], m: usize) -> (Vec<i64>, Vec<i64>) {
    let mp = axes[0].len();
    let (mut col, mut col_at) = (vec![f32::INFINITY; mp], vec![0u32; mp]);
    let [ax, ay, az] = axes;
    let (ax, ay, az) = (
        ax.as_chunks::<LANES>().0,
        ay.as_chunks::<LANES>().0,
        az.as_chunks::<LANES>().0,
    );
    let mut to_b = Vec::with_capacity(pa.len() / 3);
    for (i, p) in pa.chunks_exact(3).enumerate() {
        let (x, y, z) = (p[0], p[1], p[2]);
        let (mut best, mut at) = ([f32::INFINITY; LANES], [0u32; LANES]);
        let cols = col.as_chunks_mut::<LANES>().0.iter_mut();
        let ats = col_at.as_chunks_mut::<LANES>().0.iter_mut();
        for (c, (((xs, ys), zs), (cm, ca))) in
            ax.iter().zip(ay).zip(az).zip(cols.zip(ats)).enumerate()
        {
            for l in 0..LANES {
                let d = (x - xs[l]).powi(2) + (y - ys[l]).powi(2) + (z - zs[l]).powi(2);
                let j = (c * LANES + l) as u32;
                let closer = d < best[l];
                best[l] = if closer { d } else { best[l] };
                at[l] = if closer { j } else { at[l] };
                let nearer = d < cm[l];
                cm[l] = if nearer { d } else { cm[l] };
                ca[l] = if nearer { i as u32 } else { ca[l] };
            }
        }
        let mut k = 0;
        for l in 1..LANES {
            if best[l] < best[k] || (best[l] == best[k] && at[l] < at[k]) {
                k = l;
            }
        }
        to_b.push(i64::from(at[k]));
    }
    (to_b, col_at[..m].iter().map(|&i| i64::from(i)).collect())
}

/// [`scan`] compiled for AVX2 (eight lanes a step; no FMA, so the distances round as
/// the portable build's do and the nearest points are the same).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn scan_avx2(pa: &[f32], axes: &[Vec<f32>; 3], m: usize) -> (Vec<i64>, Vec<i64>) {
    scan(pa, axes, m)
}

/// ContactOpt's contact maps of hand vertices `v` (`[B, V, 3]`) on object points `o`
/// with outward normals `n_o` (`[B, N, 3]`): `(object [B, N], hand [B, V])`,
/// differentiable with respect to `v` (the nearest points are chosen without a
/// gradient).
pub fn contact_maps(
    v: &Tensor,
    o: &Tensor,
    n_o: &Tensor,
) -> Result<(Tensor, Tensor), RefinerError> {
    let (to_hand, to_object) = nearest_both(o, v)?;
    let object = capsule_contact(&gather_rows(v, &to_hand), o, n_o);
    let hand = capsule_contact(
        v,
        &gather_rows(o, &to_object),
        &gather_rows(n_o, &to_object),
    );
    Ok((object, hand))
}

/// ContactOpt's asymmetric L1 contact loss per row: mean over points of
/// |(t − c) + asymmetry · ReLU(t − c)| (missing contact costs 1 + asymmetry times).
pub fn contact_loss(target: &Tensor, current: &Tensor, asymmetry: f64) -> Tensor {
    let d = target - current;
    (&d + d.relu() * asymmetry)
        .abs()
        .mean_dim(&[-1i64][..], false, d.kind())
}

/// ContactOpt's penetration per row of the hand vertices' signed distances `d`
/// (`[B, V]`): mean of ReLU(−d − 2 mm).
pub fn penetration(d: &Tensor) -> Tensor {
    (-d - ALLOWED_PENETRATION)
        .relu()
        .mean_dim(&[-1i64][..], false, d.kind())
}

/// Contact values in [0, 1] → bins 0..=9 (ContactOpt's `val_to_class`).
pub fn val_to_class(c: &Tensor) -> Tensor {
    (c * BINS as f64)
        .floor()
        .clamp(0.0, (BINS - 1) as f64)
        .to_kind(Kind::Int64)
}

/// Per-bin scores `[..., 10]` → the centre of the best bin (ContactOpt's `class_to_val`).
pub fn class_to_val(scores: &Tensor) -> Tensor {
    (scores.argmax(-1, false).to_kind(scores.kind()) + 0.5) / BINS as f64
}

/// Outward unit normals `[B, N, 3]` of `field` at points `o` (`[B, N, 3]`): the
/// normalised gradient of its signed distance.
pub fn surface_normals(field: &GridSdf, o: &Tensor) -> Result<Tensor, RefinerError> {
    let g = tch::with_grad(|| -> Result<Tensor, RefinerError> {
        let p = o.detach().set_requires_grad(true);
        let d = field.lookup(&p)?;
        Tensor::run_backward(&[d.sum(d.kind())], &[&p], false, false)
            .pop()
            .ok_or_else(|| RefinerError::Input("no gradient of the signed distance".into()))
    })?;
    let len = (g.square().sum_dim_intlist(&[-1i64][..], true, g.kind()) + 1e-24).sqrt();
    Ok((g / len).to_kind(o.kind()))
}

/// ContactOpt's 25 features of the hand `[B, V, F]` and the object `[B, N, F]` (no
/// gradient): hand vertices `v` with normals `n_v` and keypoints `kp` (`[B, 21, 3]`),
/// object points `o` with normals `n_o`.
pub fn features(
    v: &Tensor,
    n_v: &Tensor,
    kp: &Tensor,
    o: &Tensor,
    n_o: &Tensor,
) -> Result<(Tensor, Tensor), RefinerError> {
    let _g = tch::no_grad_guard();
    let kind = v.kind();
    let (to_object, to_hand) = nearest_both(v, o)?;
    let side = |p: &Tensor, n: &Tensor, other: &Tensor, idx: &Tensor, flag: f64| {
        let dot = |a: &Tensor, b: &Tensor| (a * b).sum_dim_intlist(&[-1i64][..], true, kind);
        let centroid = other.mean_dim(&[1i64][..], true, kind);
        let to = gather_rows(other, idx) - p;
        let dist = to.norm_scalaropt_dim(2, [-1], true);
        let joints = (p.unsqueeze(2) - kp.unsqueeze(1)).norm_scalaropt_dim(2, [-1], false);
        Tensor::cat(
            &[
                p.ones_like().narrow(-1, 0, 1) * flag,
                dot(&(p - centroid), n),
                dist,
                dot(&to, n),
                joints,
            ],
            -1,
        )
    };
    Ok((
        side(v, n_v, o, &to_object, 1.0),
        side(o, n_o, v, &to_hand, 0.0),
    ))
}

/// ContactOpt's frame for the cloud `[B, M, 3]` of hand vertices `v` and object points
/// `o`: rows `(x, y, z)` of a rotation `[B, 3, 3]` and the origin `[B, 1, 3]`, with x
/// from the object's centroid to the hand's and y ⟂ x through `roll` (`[B, 3]`, not
/// parallel to x).
fn frame(v: &Tensor, o: &Tensor, roll: &Tensor) -> (Tensor, Tensor) {
    let kind = v.kind();
    let unit = |t: Tensor| {
        let n = (t.square().sum_dim_intlist(&[-1i64][..], true, kind) + 1e-24).sqrt();
        t / n
    };
    let oc = o.mean_dim(&[1i64][..], false, kind);
    let x = unit(v.mean_dim(&[1i64][..], false, kind) - &oc);
    let y = unit(x.cross(roll, -1));
    let z = unit(x.cross(&y, -1));
    (Tensor::stack(&[x, y, z], 1), oc.unsqueeze(1))
}

/// The per-sample index structure of PointNet++ on one cloud: centres, balls and the
/// interpolation back, all from the positions alone.
struct Graph {
    /// `[B, n1]` centres of level 1 among the cloud's M points; `[B, n1, K]` their balls.
    centres1: Tensor,
    balls1: Tensor,
    /// `[B, n2]` centres of level 2 among level 1's; `[B, n2, K]` their balls.
    centres2: Tensor,
    balls2: Tensor,
    /// Level 1's points' 3 nearest level-2 centres and weights, `[B, n1, 3]`.
    up2: (Tensor, Tensor),
    /// The cloud's points' 3 nearest level-1 centres and weights, `[B, M, 3]`.
    up1: (Tensor, Tensor),
}

fn d2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// Farthest-point sampling of `m` of `p`, from its first point.
fn fps(p: &[[f32; 3]], m: usize) -> Vec<usize> {
    let mut far = vec![f32::INFINITY; p.len()];
    let mut out = Vec::with_capacity(m);
    let mut cur = 0;
    for _ in 0..m {
        out.push(cur);
        let c = p[cur];
        let (mut best, mut bd) = (0, -1.0);
        for (i, q) in p.iter().enumerate() {
            far[i] = far[i].min(d2(q, &c));
            if far[i] > bd {
                (best, bd) = (i, far[i]);
            }
        }
        cur = best;
    }
    out
}

/// The first `k` points of `p` (by index) within `r` of each centre, the first repeated
/// to fill; `[centres × k]`.
fn balls(p: &[[f32; 3]], centres: &[usize], r: f64, k: usize) -> Vec<i64> {
    let r2 = (r * r) as f32;
    let mut out = Vec::with_capacity(centres.len() * k);
    for &c in centres {
        let start = out.len();
        for (i, q) in p.iter().enumerate() {
            if out.len() - start == k {
                break;
            }
            if d2(q, &p[c]) <= r2 {
                out.push(i as i64);
            }
        }
        // The centre is its own neighbour (unless its coordinates are not finite: then
        // itself, and the row's output is not finite either).
        let first = out.get(start).copied().unwrap_or(c as i64);
        out.resize(start + k, first);
    }
    out
}

/// For each of `dst`, its 3 nearest of `src` (fewer repeated) and PyTorch Geometric's
/// `knn_interpolate` weights 1 / max(d², 1e-16), normalised.
fn three_nearest(src: &[[f32; 3]], dst: &[[f32; 3]]) -> (Vec<i64>, Vec<f32>) {
    let (mut idx, mut w) = (
        Vec::with_capacity(dst.len() * 3),
        Vec::with_capacity(dst.len() * 3),
    );
    for q in dst {
        let mut best = [(f32::INFINITY, 0usize); 3];
        for (i, s) in src.iter().enumerate() {
            let d = d2(q, s);
            if d < best[2].0 {
                best[2] = (d, i);
                best.sort_by(|a, b| a.0.total_cmp(&b.0));
            }
        }
        let k = src.len().min(3);
        let inv: Vec<f32> = (0..3)
            .map(|j| {
                let (d, _) = best[j.min(k - 1)];
                1.0 / d.max(1e-16)
            })
            .collect();
        let sum: f32 = inv.iter().sum();
        for j in 0..3 {
            idx.push(best[j.min(k - 1)].1 as i64);
            w.push(inv[j] / sum);
        }
    }
    (idx, w)
}

impl Graph {
    /// The structure of clouds `pos` (`[B, M, 3]`, any device) with balls of `k`.
    fn of(pos: &Tensor, k: usize) -> Result<Self, RefinerError> {
        let s = pos.size();
        let (b, m) = (s[0] as usize, s[1] as usize);
        let flat: Vec<f32> = Vec::try_from(
            pos.detach()
                .to_kind(Kind::Float)
                .to_device(Device::Cpu)
                .reshape([-1]),
        )?;
        let n1 = ((m as f64 * SA[0].0).ceil() as usize).max(1);
        let n2 = ((n1 as f64 * SA[1].0).ceil() as usize).max(1);
        let mut parts: [Vec<i64>; 6] = Default::default();
        let (mut w2, mut w1) = (Vec::new(), Vec::new());
        for row in 0..b {
            let p: Vec<[f32; 3]> = flat[row * m * 3..(row + 1) * m * 3]
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect();
            let c1 = fps(&p, n1);
            let p1: Vec<[f32; 3]> = c1.iter().map(|&i| p[i]).collect();
            let c2 = fps(&p1, n2);
            let p2: Vec<[f32; 3]> = c2.iter().map(|&i| p1[i]).collect();
            parts[0].extend(c1.iter().map(|&i| i as i64));
            parts[1].extend(balls(&p, &c1, SA[0].1, k));
            parts[2].extend(c2.iter().map(|&i| i as i64));
            parts[3].extend(balls(&p1, &c2, SA[1].1, k));
            let (i2, x2) = three_nearest(&p2, &p1);
            let (i1, x1) = three_nearest(&p1, &p);
            parts[4].extend(i2);
            parts[5].extend(i1);
            w2.extend(x2);
            w1.extend(x1);
        }
        let dev = pos.device();
        let (bi, ki) = (b as i64, k as i64);
        let t = |v: &[i64], shape: &[i64]| Tensor::from_slice(v).view(shape).to_device(dev);
        let w = |v: &[f32], shape: &[i64]| {
            Tensor::from_slice(v)
                .view(shape)
                .to_kind(pos.kind())
                .to_device(dev)
        };
        let (n1, n2, m) = (n1 as i64, n2 as i64, m as i64);
        Ok(Self {
            centres1: t(&parts[0], &[bi, n1]),
            balls1: t(&parts[1], &[bi, n1, ki]),
            centres2: t(&parts[2], &[bi, n2]),
            balls2: t(&parts[3], &[bi, n2, ki]),
            up2: (t(&parts[4], &[bi, n1, 3]), w(&w2, &[bi, n1, 3])),
            up1: (t(&parts[5], &[bi, m, 3]), w(&w1, &[bi, m, 3])),
        })
    }
}

/// PyTorch Geometric's MLP: (Linear, ReLU, BatchNorm) per layer, on `[R, C]`.
struct Mlp(Vec<(nn::Linear, nn::BatchNorm)>);

impl Mlp {
    fn new(p: nn::Path<'_>, ch: &[i64]) -> Self {
        Self(
            ch.windows(2)
                .enumerate()
                .map(|(i, w)| {
                    (
                        nn::linear(&p / format!("lin{i}"), w[0], w[1], Default::default()),
                        nn::batch_norm1d(&p / format!("bn{i}"), w[1], Default::default()),
                    )
                })
                .collect(),
        )
    }

    /// On `[..., C]`: the leading dims are flattened for BatchNorm and restored.
    fn forward(&self, x: &Tensor, train: bool) -> Tensor {
        let s = x.size();
        let mut y = x.reshape([-1, s[s.len() - 1]]);
        for (l, bn) in &self.0 {
            y = bn.forward_t(&l.forward(&y).relu(), train);
        }
        let mut out = s[..s.len() - 1].to_vec();
        out.push(y.size()[1]);
        y.reshape(out.as_slice())
    }
}

/// Rows `idx` (`[B, m, K]`) of `x` (`[B, M, C]`) → `[B, m, K, C]`.
fn gather_balls(x: &Tensor, idx: &Tensor) -> Tensor {
    let s = idx.size();
    gather_rows(x, &idx.reshape([s[0], -1])).reshape([s[0], s[1], s[2], -1])
}

/// Inverse-distance interpolation of `x` (`[B, n, C]`) onto the points whose 3 nearest
/// are `(idx, w)` (`[B, m, 3]`).
fn interpolate(x: &Tensor, (idx, w): &(Tensor, Tensor)) -> Tensor {
    (gather_balls(x, idx) * w.unsqueeze(-1)).sum_dim_intlist(&[2i64][..], false, x.kind())
}

/// DeepContact (a VarStore that also holds the BatchNorm statistics and the pose PCA
/// basis).
pub struct DeepContact {
    pub vs: nn::VarStore,
    pub points: i64,
    pub vertices: i64,
    pub config: ContactoptConfig,
    /// `[15, 45]` the finger poses' principal directions (not trained: fit to the train
    /// split's grasps when the training starts, saved with the weights).
    pub pca: Tensor,
    sa1: Mlp,
    sa2: Mlp,
    global: Mlp,
    fp3: Mlp,
    fp2: Mlp,
    fp1: Mlp,
    head: [nn::Linear; 3],
}

impl DeepContact {
    /// A freshly initialised network for a hand of `vertices` vertices (weights from
    /// tch's generator: seed it first).
    pub fn new(cfg: &ContactoptConfig, vertices: i64, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        // ContactOpt's widths are multiples of 64; `width` scales them all.
        let c = |k: i64| (k * cfg.width as i64 / 64).max(1);
        let (f, l1, l2, g) = (FEATURES, c(128), c(256), c(1024));
        Self {
            sa1: Mlp::new(&p / "sa1", &[3 + f, c(64), c(64), l1]),
            sa2: Mlp::new(&p / "sa2", &[l1 + 3, c(128), c(128), l2]),
            global: Mlp::new(&p / "sa3", &[l2 + 3, c(256), c(512), g]),
            fp3: Mlp::new(&p / "fp3", &[g + l2, c(256), c(256)]),
            fp2: Mlp::new(&p / "fp2", &[c(256) + l1, c(256), c(128)]),
            fp1: Mlp::new(&p / "fp1", &[c(128) + f, c(128), c(128), c(128)]),
            head: [
                nn::linear(&p / "head1", c(128), c(128), Default::default()),
                nn::linear(&p / "head2", c(128), c(128), Default::default()),
                nn::linear(&p / "head3", c(128), BINS, Default::default()),
            ],
            pca: p.zeros_no_train("pose_pca", &[PCA, 45]),
            points: cfg.points as i64,
            vertices,
            config: cfg.clone(),
            vs,
        }
    }

    /// One set-abstraction level: each centre's ball through the MLP on
    /// (features, position − centre), max-pooled; `(features, positions)` of the centres.
    fn abstract_level(
        mlp: &Mlp,
        x: &Tensor,
        pos: &Tensor,
        centres: &Tensor,
        balls: &Tensor,
        train: bool,
    ) -> (Tensor, Tensor) {
        let c = gather_rows(pos, centres);
        let rel = gather_balls(pos, balls) - c.unsqueeze(2);
        let e = Tensor::cat(&[gather_balls(x, balls), rel], -1);
        (mlp.forward(&e, train).amax(&[2i64][..], false), c)
    }

    /// Log-probabilities of the 10 bins `[B, M, 10]` of the cloud `pos` (`[B, M, 3]`,
    /// in ContactOpt's frame) with features `x` (`[B, M, 25]`).
    fn forward_cloud(&self, pos: &Tensor, x: &Tensor, g: &Graph, train: bool) -> Tensor {
        let (x1, p1) = Self::abstract_level(&self.sa1, x, pos, &g.centres1, &g.balls1, train);
        let (x2, p2) = Self::abstract_level(&self.sa2, &x1, &p1, &g.centres2, &g.balls2, train);
        let n2 = x2.size()[1];
        let h = self
            .global
            .forward(&Tensor::cat(&[&x2, &p2], -1), train)
            .amax(&[1i64][..], true);
        let y3 = self.fp3.forward(
            &Tensor::cat(&[h.expand([-1, n2, -1], false), x2], -1),
            train,
        );
        let y2 = self
            .fp2
            .forward(&Tensor::cat(&[interpolate(&y3, &g.up2), x1], -1), train);
        let y1 = self.fp1.forward(
            &Tensor::cat(&[interpolate(&y2, &g.up1), x.shallow_clone()], -1),
            train,
        );
        let y = self.head[0].forward(&y1).relu().dropout(0.5, train);
        let y = self.head[1].forward(&y).dropout(0.5, train);
        self.head[2].forward(&y).log_softmax(-1, y.kind())
    }

    /// Bin log-probabilities `(hand [B, V, 10], object [B, N, 10])` of the grasp
    /// `pose` (`[B, 51]`) on object points `o` with normals `n_o` (`[B, N, 3]`); `roll`
    /// (`[B, 3]`) fixes the cloud's frame about its axis.
    pub fn forward(
        &self,
        layer: &HandLayer,
        pose: &Tensor,
        o: &Tensor,
        n_o: &Tensor,
        roll: &Tensor,
        train: bool,
    ) -> Result<(Tensor, Tensor), RefinerError> {
        let b = pose.size()[0];
        if o.size() != [b, self.points, 3] || n_o.size() != o.size() {
            return Err(RefinerError::Input(format!(
                "DeepContact takes [B, {}, 3] object points and normals; got {:?} and {:?}",
                self.points,
                o.size(),
                n_o.size()
            )));
        }
        if layer.num_vertices() != self.vertices {
            return Err(RefinerError::Input(format!(
                "this DeepContact is for a hand of {} vertices, not {}",
                self.vertices,
                layer.num_vertices()
            )));
        }
        let (x, pos) = tch::no_grad(|| -> Result<(Tensor, Tensor), RefinerError> {
            let out = layer.forward_pose(&pose.to_kind(layer.kind()))?;
            let v = out.vertices;
            let (fh, fo) = features(&v, &layer.vertex_normals(&v), &out.keypoints, o, n_o)?;
            let (r, origin) = frame(&v, o, roll);
            let pos = (Tensor::cat(&[&v, o], 1) - origin).matmul(&r.transpose(1, 2));
            Ok((Tensor::cat(&[fh, fo], 1), pos))
        })?;
        let g = Graph::of(&pos, self.config.neighbours)?;
        let lp = self.forward_cloud(&pos, &x, &g, train);
        let v = self.vertices;
        Ok((lp.narrow(1, 0, v), lp.narrow(1, v, self.points)))
    }
}

/// World +z for each of `b` rows (world +y where the hand lies straight above the
/// object): the inference roll.
fn upright_roll(v: &Tensor, o: &Tensor) -> Tensor {
    let kind = v.kind();
    let x = v.mean_dim(&[1i64][..], false, kind) - o.mean_dim(&[1i64][..], false, kind);
    let len = x.norm_scalaropt_dim(2, [-1], false) + 1e-12;
    let vertical = (x.select(1, 2).abs() / len)
        .gt(0.99)
        .to_kind(kind)
        .unsqueeze(1);
    let z = Tensor::from_slice(&[0.0f64, 0.0, 1.0])
        .to_kind(kind)
        .to_device(v.device());
    let y = Tensor::from_slice(&[0.0f64, 1.0, 0.0])
        .to_kind(kind)
        .to_device(v.device());
    z * (1.0 - &vertical) + y * vertical
}

/// Random unit vectors `[b, 3]` from tch's generator (training's random roll).
fn random_roll(b: i64, kind: Kind, device: Device) -> Tensor {
    let r = Tensor::randn([b, 3], (kind, device));
    let n = r.norm_scalaropt_dim(2, [-1], true) + 1e-12;
    r / n
}

/// Principal directions `[15, 45]` of finger poses `[n, 45]` (rows beyond the data's
/// rank are zero).
fn pose_pca(poses: &Tensor) -> Result<Tensor, RefinerError> {
    let x = poses.to_kind(Kind::Double);
    let centred = &x - x.mean_dim(&[0i64][..], true, Kind::Double);
    let (_, _, v) = centred.svd(true, true);
    let vh = v.transpose(0, 1);
    let k = vh.size()[0].min(PCA);
    let basis = Tensor::zeros([PCA, 45], (Kind::Double, Device::Cpu));
    basis.narrow(0, 0, k).copy_(&vh.narrow(0, 0, k));
    Ok(basis)
}

/// What DeepContact's training computes once: the training objects' points and normals
/// (one row per object of the training field) and the bins' class weights.
pub struct Aux {
    pub points: Tensor,
    pub normals: Tensor,
    /// `[10]`: 1 / (10 × the bin's frequency over the train grasps' hand and object
    /// points), clamped to [0.1, 10].
    pub class_weights: Tensor,
}

impl Aux {
    fn rows(&self, rows: &[i64]) -> (Tensor, Tensor) {
        let idx = Tensor::from_slice(rows).to_device(self.points.device());
        (
            self.points.index_select(0, &idx),
            self.normals.index_select(0, &idx),
        )
    }
}

/// Ground-truth contact bins `(hand [B, V], object [B, N])` of grasps `gt` on `o`.
fn true_bins(
    layer: &HandLayer,
    gt: &Tensor,
    o: &Tensor,
    n_o: &Tensor,
) -> Result<(Tensor, Tensor), RefinerError> {
    let _g = tch::no_grad_guard();
    let (obj, hand) = contact_maps(&hand_vertices(layer, gt)?, o, n_o)?;
    Ok((val_to_class(&hand), val_to_class(&obj)))
}

impl Learner for DeepContact {
    type Config = ContactoptConfig;
    type Aux = Aux;
    const NAME: &'static str = "DeepContact";
    const FORMAT: &'static str = "tpgp-deepcontact";
    const WEIGHTS: &'static str = WEIGHTS;
    const SIDECAR: &'static str = SIDECAR;
    const VAL_METRIC: &'static str = "mean absolute error of the contact (best bin's centre) against the ground truth's, per hand vertex and object point";

    fn schedule(cfg: &ContactoptConfig) -> Schedule {
        crate::train::schedule_of!(cfg)
    }
    fn check_config(cfg: &ContactoptConfig) -> Result<(), (String, String)> {
        crate::train::check_section(|c| c.contactopt = cfg.clone())
    }

    /// The optimisation's settings do not change the network.
    fn same_training(a: &ContactoptConfig, b: &ContactoptConfig) -> bool {
        let train = |c: &ContactoptConfig| ContactoptConfig {
            opt_iters: 0,
            opt_lr: 0.0,
            restarts: 0,
            restart_rot_deg: 0.0,
            restart_transl: 0.0,
            hand_weight: 0.0,
            asymmetry: 0.0,
            penetration_weight: 0.0,
            ..c.clone()
        };
        train(a) == train(b)
    }

    fn create(cfg: &ContactoptConfig, layer: &HandLayer) -> Self {
        DeepContact::new(cfg, layer.num_vertices(), layer.device())
    }

    fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    fn var_store_mut(&mut self) -> &mut nn::VarStore {
        &mut self.vs
    }

    /// Also fits the pose PCA basis to the train grasps (into the network's variable).
    fn aux(&self, layer: &HandLayer, data: &TrainData<'_>) -> Result<Aux, RefinerError> {
        let _g = tch::no_grad_guard();
        let (kind, device) = (layer.kind(), layer.device());
        let points = object_points(data.field, self.points as usize, kind)?.to_device(device);
        let normals = surface_normals(data.field, &points)?;
        let gt = crate::train::poses(
            &data.train.gt,
            &(0..data.train.gt.len()).collect::<Vec<_>>(),
        );
        self.pca
            .shallow_clone()
            .copy_(&pose_pca(&gt.narrow(1, 6, 45))?.to_kind(self.pca.kind()));
        let mut count = vec![0f64; BINS as usize];
        for chunk in (0..data.train.gt.len()).collect::<Vec<_>>().chunks(64) {
            let rows: Vec<i64> = chunk.iter().map(|&i| data.train.object[i] as i64).collect();
            let idx = Tensor::from_slice(&rows).to_device(device);
            let (h, o) = true_bins(
                layer,
                &crate::train::poses(&data.train.gt, chunk),
                &points.index_select(0, &idx),
                &normals.index_select(0, &idx),
            )?;
            for bins in [h, o] {
                let c: Vec<i64> = Vec::try_from(bins.reshape([-1]).bincount(None::<Tensor>, BINS))?;
                for (k, n) in c.into_iter().enumerate() {
                    count[k] += n as f64;
                }
            }
        }
        let total: f64 = count.iter().sum::<f64>().max(1.0);
        let w: Vec<f64> = count
            .iter()
            .map(|&n| (total / (BINS as f64 * n.max(1.0))).clamp(0.1, 10.0))
            .collect();
        Ok(Aux {
            points,
            normals,
            class_weights: Tensor::from_slice(&w).to_kind(kind).to_device(device),
        })
    }

    fn loss(&self, aux: &Aux, b: &Batch<'_>) -> Result<Tensor, RefinerError> {
        let (o, n_o) = aux.rows(b.rows);
        let (hand, obj) = true_bins(b.layer, b.gt, &o, &n_o)?;
        let pose = b.input.to_kind(o.kind()).to_device(o.device());
        let roll = random_roll(pose.size()[0], o.kind(), o.device());
        let (lh, lo) = self.forward(b.layer, &pose, &o, &n_o, &roll, true)?;
        let nll = |lp: &Tensor, bins: &Tensor| {
            lp.reshape([-1, BINS]).g_nll_loss(
                &bins.reshape([-1]),
                Some(&aux.class_weights),
                Reduction::Mean,
                -100,
            )
        };
        Ok(nll(&lo, &obj) + nll(&lh, &hand))
    }

    fn val_error(&self, aux: &Aux, b: &Batch<'_>) -> Result<(f64, f64), RefinerError> {
        let (o, n_o) = aux.rows(b.rows);
        let kind = o.kind();
        let (obj_gt, hand_gt) = contact_maps(&hand_vertices(b.layer, b.gt)?, &o, &n_o)?;
        let pose = b.input.to_kind(kind).to_device(o.device());
        let v = hand_vertices(b.layer, &pose)?;
        let (lh, lo) = self.forward(b.layer, &pose, &o, &n_o, &upright_roll(&v, &o), false)?;
        let (obj_in, hand_in) = contact_maps(&v, &o, &n_o)?;
        let err = |h: &Tensor, ob: &Tensor| -> Result<f64, RefinerError> {
            let all = Tensor::cat(&[(h - &hand_gt).abs(), (ob - &obj_gt).abs()], 1);
            Ok(f64::try_from(
                all.mean_dim(&[1i64][..], false, Kind::Double)
                    .sum(Kind::Double),
            )?)
        };
        Ok((
            err(&class_to_val(&lh), &class_to_val(&lo))?,
            err(&hand_in, &obj_in)?,
        ))
    }
}

/// A trained DeepContact and ContactOpt's optimisation as a [`GraspRefiner`].
pub struct ContactOpt<'a> {
    pub net: &'a DeepContact,
    pub layer: &'a HandLayer,
    /// The optimisation's settings (`opt_*`, `restarts`, the weights; the run's config,
    /// not the checkpoint's).
    pub cfg: &'a ContactoptConfig,
    /// The restarts' draws come from this and each input row's values.
    pub seed: u64,
}

/// Euler angles `[n, 3]` (radians; ContactOpt's 'ZYX' convention) → rotations
/// `[n, 3, 3]` = R_z(a₀) R_y(a₁) R_x(a₂).
fn euler_zyx(a: &Tensor) -> Tensor {
    let axis = |k: usize, col: i64| {
        let mut e = [0.0f64; 3];
        e[k] = 1.0;
        let unit = Tensor::from_slice(&e)
            .to_kind(a.kind())
            .to_device(a.device());
        rodrigues(&(a.select(1, col).unsqueeze(1) * unit.unsqueeze(0)))
    };
    axis(2, 0).matmul(&axis(1, 1)).matmul(&axis(0, 2))
}

impl ContactOpt<'_> {
    /// The restarts' starting grasps of `target` (`[b, 51]`, f64 on the CPU):
    /// `[b · R, 51]`, sample-major.
    fn starts(&self, target: &Tensor) -> Result<Tensor, RefinerError> {
        let cfg = self.cfg;
        let r = cfg.restarts as i64;
        let rows: Vec<f64> = Vec::try_from(target.reshape([-1]))?;
        let (mut rot, mut shift) = (Vec::new(), Vec::new());
        for row in rows.chunks_exact(51) {
            let mut f = util::Fnv::new();
            f.f64s(row);
            let mut rng = SplitMix(self.seed ^ f.value());
            for _ in 0..r {
                for _ in 0..3 {
                    rot.push(rng.gaussian() * cfg.restart_rot_deg.to_radians());
                }
                for _ in 0..3 {
                    shift.push(rng.gaussian() * cfg.restart_transl);
                }
            }
        }
        let n = target.size()[0] * r;
        let start = target.repeat_interleave_self_int(r, Some(0), None);
        let turn = euler_zyx(&Tensor::from_slice(&rot).view([n, 3]));
        let orient = matrix_to_axis_angle(&turn.matmul(&rodrigues(&start.narrow(1, 3, 3))));
        Ok(Tensor::cat(
            &[
                start.narrow(1, 0, 3) + Tensor::from_slice(&shift).view([n, 3]),
                orient,
                start.narrow(1, 6, 45),
            ],
            1,
        ))
    }

    /// The object points `[b, N, 3]` and normals ContactOpt works on for `field`'s rows.
    pub fn object(&self, field: &GridSdf) -> Result<(Tensor, Tensor), RefinerError> {
        let (kind, device) = (self.layer.kind(), self.layer.device());
        let o = object_points(field, self.net.points as usize, kind)?.to_device(device);
        let n_o = surface_normals(field, &o)?;
        Ok((o, n_o))
    }

    /// The contact DeepContact predicts for grasps `target` (`[b, 51]`, the layer's
    /// kind) on object points and normals `object`: `(hand [b, V], object [b, N])`.
    pub fn predict(
        &self,
        target: &Tensor,
        (o, n_o): (&Tensor, &Tensor),
    ) -> Result<(Tensor, Tensor), RefinerError> {
        tch::no_grad(|| {
            let v = hand_vertices(self.layer, target)?;
            let (lh, lo) =
                self.net
                    .forward(self.layer, target, o, n_o, &upright_roll(&v, o), false)?;
            Ok((class_to_val(&lh), class_to_val(&lo)))
        })
    }

    /// ContactOpt's objective per row of grasps `pose` (`[b, 51]`) on `field`'s rows
    /// (with `object`'s points and normals) against the target contact: object contact
    /// loss + `hand_weight` · hand contact loss + `penetration_weight` · penetration.
    pub fn objective(
        &self,
        field: &GridSdf,
        pose: &Tensor,
        (o, n_o): (&Tensor, &Tensor),
        hand_t: &Tensor,
        obj_t: &Tensor,
    ) -> Result<Tensor, RefinerError> {
        let cfg = self.cfg;
        let v = self.layer.forward_pose(pose)?.vertices;
        let (co, ch) = contact_maps(&v, o, n_o)?;
        Ok(contact_loss(obj_t, &co, cfg.asymmetry)
            + contact_loss(hand_t, &ch, cfg.asymmetry) * cfg.hand_weight
            + penetration(&field.lookup(&v)?) * cfg.penetration_weight)
    }

    /// Optimises targets `[b, 51]` (the layer's kind) on `field`'s rows towards the
    /// contact DeepContact predicts from them.
    fn optimise(&self, field: &GridSdf, target: &Tensor) -> Result<Tensor, RefinerError> {
        let (o, n_o) = self.object(field)?;
        let (hand_t, obj_t) = self.predict(target, (&o, &n_o))?;
        self.towards(field, target, (&o, &n_o), &hand_t, &obj_t)
    }

    /// ContactOpt's optimisation of grasps `target` (`[b, 51]`, the layer's kind) on
    /// `field`'s rows, with object points and normals `object` ([`Self::object`]),
    /// towards the hand contact `hand_t` (`[b, V]`) and object contact `obj_t`
    /// (`[b, N]`): each row's best restart's final parameters.
    pub fn towards(
        &self,
        field: &GridSdf,
        target: &Tensor,
        (o, n_o): (&Tensor, &Tensor),
        hand_t: &Tensor,
        obj_t: &Tensor,
    ) -> Result<Tensor, RefinerError> {
        let cfg = self.cfg;
        let (kind, device) = (self.layer.kind(), self.layer.device());
        let b = target.size()[0];
        let r = cfg.restarts as i64;
        let rep = |t: &Tensor| t.repeat_interleave_self_int(r, Some(0), None);
        let (o, n_o, hand_t, obj_t) = (rep(o), rep(n_o), rep(hand_t), rep(obj_t));
        let rows: Vec<i64> = (0..b)
            .flat_map(|i| std::iter::repeat_n(i, r as usize))
            .collect();
        let f = field.select_rows(&rows)?;
        let start = self
            .starts(&target.to_kind(Kind::Double).to_device(Device::Cpu))?
            .to_kind(kind)
            .to_device(device);
        let pca = self.net.pca.to_kind(kind).to_device(device);
        let dim = 3 + PCA + 3;
        let mut x = Tensor::zeros([b * r, dim], (kind, device)).set_requires_grad(true);
        let (mut m, mut v2, mut vmax) = (x.zeros_like(), x.zeros_like(), x.zeros_like());
        let mut last: Option<(Tensor, Tensor)> = None;
        for it in 0..cfg.opt_iters {
            let pose = Tensor::cat(
                &[
                    start.narrow(1, 0, 3) + x.narrow(1, 3 + PCA, 3) * TRANSL_SCALE,
                    start.narrow(1, 3, 3) + x.narrow(1, 0, 3),
                    start.narrow(1, 6, 45) + x.narrow(1, 3, PCA).matmul(&pca),
                ],
                1,
            );
            let loss = self.objective(&f, &pose, (&o, &n_o), &hand_t, &obj_t)?;
            last = Some((pose.detach(), loss.detach()));
            loss.sum(kind).backward();
            let g = x.grad();
            let _ng = tch::no_grad_guard();
            // PyTorch's Adam with AMSGrad.
            let t = (it + 1) as i32;
            m = &m * BETAS.0 + &g * (1.0 - BETAS.0);
            v2 = &v2 * BETAS.1 + g.square() * (1.0 - BETAS.1);
            vmax = vmax.maximum(&v2);
            let (c1, c2) = (1.0 - BETAS.0.powi(t), 1.0 - BETAS.1.powi(t));
            let denom = (&vmax / c2).sqrt() + EPS;
            x = (x.detach() - &m / denom * (cfg.opt_lr / c1)).set_requires_grad(true);
        }
        let Some((pose, loss)) = last else {
            return Ok(target.shallow_clone());
        };
        // The restart with the lowest final loss; a non-finite loss never wins.
        let loss = loss.nan_to_num(f64::INFINITY, None, None).view([b, r]);
        let best = loss.argmin(1, false) + Tensor::arange(b, (Kind::Int64, device)) * r;
        Ok(pose.index_select(0, &best))
    }
}

impl GraspRefiner for ContactOpt<'_> {
    /// Each chunk holds as many samples as fit `CHUNK_ROWS` rows with their
    /// restarts.
    fn refine(&self, field: &GridSdf, target: &Tensor) -> Result<Refined, PlanError> {
        crate::refine_in_chunks(
            self.layer,
            field,
            target,
            crate::CHUNK_ROWS / self.cfg.restarts.max(1),
            ("ContactOpt's optimisation", "contactopt.opt_lr"),
            |f, t| self.optimise(f, t),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn farthest_points_balls_and_interpolation_weights_match_hand_computed_ones() {
        // Five points on a line: from 0, the farthest is 4, then the middle 2.
        let p: Vec<[f32; 3]> = [0.0, 0.1, 0.2, 0.3, 0.4].map(|x| [x, 0.0, 0.0]).to_vec();
        assert_eq!(fps(&p, 3), vec![0, 4, 2]);
        // Balls of 0.15 m about 0 and 2, three slots: {0, 1} padded with 0; {1, 2, 3}.
        assert_eq!(balls(&p, &[0, 2], 0.15, 3), vec![0, 1, 0, 1, 2, 3]);
        // Point 0.1 between sources 0 and 0.4 (and 0.2): weights ∝ 1 / d².
        let src = [[0.0, 0.0, 0.0], [0.4, 0.0, 0.0], [0.2, 0.0, 0.0]];
        let (idx, w) = three_nearest(&src, &[[0.1, 0.0, 0.0]]);
        let inv = [1.0 / 0.01f32, 1.0 / 0.01, 1.0 / 0.09];
        let sum: f32 = inv.iter().sum();
        assert_eq!(idx[2], 1);
        assert!(idx[..2].contains(&0) && idx[..2].contains(&2));
        for (j, &i) in idx.iter().enumerate() {
            let want = inv[[0, 2, 1].iter().position(|&s| s == i).unwrap_or(2)] / sum;
            assert!((w[j] - want).abs() < 1e-6, "{w:?}");
        }
        // A point on a source takes all its weight.
        let (idx, w) = three_nearest(&src, &[[0.4, 0.0, 0.0]]);
        assert_eq!(idx[0], 1);
        assert!((w[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn the_nearest_points_both_ways_are_the_brute_force_argmins() {
        // Sizes that leave a partial lane; libtorch's argmin over the exact squared
        // distances is the reference (both take the first of equal distances).
        tch::manual_seed(3);
        let a = Tensor::randn([3, 37, 3], (Kind::Float, Device::Cpu));
        let b = Tensor::randn([3, 21, 3], (Kind::Float, Device::Cpu));
        let (x, y) = nearest_both(&a, &b).unwrap();
        let d2 = (a.unsqueeze(2) - b.unsqueeze(1)).square().sum_dim_intlist(
            &[-1i64][..],
            false,
            Kind::Float,
        );
        assert!(x.equal(&d2.argmin(-1, false)));
        assert!(y.equal(&d2.argmin(1, false)));
        // A duplicated point: the first copy wins, both ways.
        let a = Tensor::from_slice(&[0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0]).view([1, 2, 3]);
        let b = Tensor::from_slice(&[0.5f32, 0.0, 0.0, 0.5, 0.0, 0.0]).view([1, 2, 3]);
        let (x, y) = nearest_both(&a, &b).unwrap();
        assert_eq!(Vec::<i64>::try_from(x.reshape([-1])).unwrap(), [0, 0]);
        assert_eq!(Vec::<i64>::try_from(y.reshape([-1])).unwrap(), [0, 0]);
    }

    #[test]
    fn euler_angles_compose_z_then_y_then_x() {
        let a = Tensor::from_slice(&[0.3f64, -0.2, 0.5]).view([1, 3]);
        let r = euler_zyx(&a);
        let (z, y, x) = (0.3f64, -0.2f64, 0.5f64);
        let rz = [
            [z.cos(), -z.sin(), 0.0],
            [z.sin(), z.cos(), 0.0],
            [0.0, 0.0, 1.0],
        ];
        let ry = [
            [y.cos(), 0.0, y.sin()],
            [0.0, 1.0, 0.0],
            [-y.sin(), 0.0, y.cos()],
        ];
        let rx = [
            [1.0, 0.0, 0.0],
            [0.0, x.cos(), -x.sin()],
            [0.0, x.sin(), x.cos()],
        ];
        let mul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
            let mut c = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
                }
            }
            c
        };
        let want = mul(mul(rz, ry), rx);
        let got: Vec<f64> = Vec::try_from(r.reshape([-1])).unwrap();
        for i in 0..9 {
            assert!((got[i] - want[i / 3][i % 3]).abs() < 1e-9, "{got:?}");
        }
    }
}
