//! The hand layer's forward pass and its backward written out per pose on the CPU, for
//! hands without pose or shape blend shapes at the mean shape (the open hand): Rodrigues,
//! the kinematic chain and linear blend skinning over each vertex's few non-zero
//! weights, in f64, rayon-parallel over poses.
//!
//! libtorch runs the same pass as some forty small operations forward and as many
//! backward, each over the whole `[poses, V, 3]` block; here each pose's work stays in
//! cache and the skinning touches only the weights that are not zero (a vertex of the
//! open hand has at most four). tch has no custom autograd functions, so the pass joins
//! the graph in two steps ([`Deferred`]): the outputs are leaves the costs are built on;
//! after the costs' backward, [`Deferred::backward`] turns the leaves' gradients into the
//! pose's and sends them on with a second backward, `Σ pose · ∂L/∂pose`.

use rayon::prelude::*;
use tch::{Device, Kind, Tensor};

use crate::{HAND_POSE_DIM, HandModel, ManoError, NUM_JOINTS, PARENTS};

/// Values per pose: translation (3), global orient (3), θp (45).
const POSE: usize = 6 + HAND_POSE_DIM;
/// Below this many posed vertices one thread is faster than waking rayon's (libtorch's
/// OpenMP workers still spin on the cores after each of its operations).
const PARALLEL_FROM: usize = 1 << 17;

type M3 = [[f64; 3]; 3];
type V3 = [f64; 3];

/// The element types the pass reads and writes (it computes in f64 either way).
pub trait Real: Copy + Default + Send + Sync + tch::kind::Element {
    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
}

impl Real for f32 {
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

impl Real for f64 {
    fn from_f64(x: f64) -> Self {
        x
    }
    fn to_f64(self) -> f64 {
        self
    }
}

/// The forward and backward of [`crate::HandLayer`]'s pass for one hand model, written
/// out; see the module docs.
#[derive(Debug, Clone)]
pub struct FusedHand {
    /// Vertex `v`'s influences are `start[v]..start[v + 1]` of `joint` / `weight`.
    start: Vec<usize>,
    joint: Vec<usize>,
    weight: Vec<f64>,
    rest: Vec<V3>,
    /// The vertices again, grouped by the joints that move them, for the forward.
    groups: Vec<Group>,
    j_rest: [V3; NUM_JOINTS],
    /// Added to θp before posing (a layer that is not flat).
    mean: Option<[f64; HAND_POSE_DIM]>,
}

/// Vertices per step of the grouped forward: AVX-512's eight doubles.
const LANES: usize = 8;

/// The vertices that one set of joints moves, [`LANES`] at a time: each block's vertex
/// indices (`usize::MAX` pads the last), rest positions per axis and, per joint of the
/// set, weights. Within a group every lane reads the same joints' transforms, so the
/// skinning sum runs lane-parallel without gathering them.
#[derive(Debug, Clone)]
struct Group {
    /// The joints, ascending: the order each vertex's terms are summed in.
    joints: Vec<usize>,
    ids: Vec<[usize; LANES]>,
    rest: Vec<[[f64; LANES]; 3]>,
    /// `weights[block · joints.len() + s]`: the weights of joint `joints[s]`.
    weights: Vec<[f64; LANES]>,
}

/// [`Group`]s of the influences `start` / `joint` / `weight` of the vertices `rest`, in
/// order of their joint sets.
fn groups(start: &[usize], joint: &[usize], weight: &[f64], rest: &[V3]) -> Vec<Group> {
    let mut by_set: std::collections::BTreeMap<&[usize], Vec<usize>> = Default::default();
    for v in 0..rest.len() {
        by_set
            .entry(&joint[start[v]..start[v + 1]])
            .or_default()
            .push(v);
    }
    by_set
        .into_iter()
        .map(|(joints, verts)| {
            let mut g = Group {
                joints: joints.to_vec(),
                ids: Vec::new(),
                rest: Vec::new(),
                weights: Vec::new(),
            };
            for block in verts.chunks(LANES) {
                let mut ids = [usize::MAX; LANES];
                let mut r = [[0.0; LANES]; 3];
                let mut w = vec![[0.0; LANES]; joints.len()];
                for (l, &v) in block.iter().enumerate() {
                    ids[l] = v;
                    for k in 0..3 {
                        r[k][l] = rest[v][k];
                    }
                    for (s, ws) in w.iter_mut().enumerate() {
                        ws[l] = weight[start[v] + s];
                    }
                }
                g.ids.push(ids);
                g.rest.push(r);
                g.weights.extend(w);
            }
            g
        })
        .collect()
}

/// A scalar field of points with its gradient (an object's signed distance), which
/// [`FusedHand::pose_in`] evaluates at the posed vertices inside its own pass: `n`
/// points per row, row b answering the poses `pose[b, ...]`. Values `[rows·n]` and
/// gradients `[rows·n·3]`; `Ok(None)` where the field cannot (its tensor path).
pub trait PointField {
    fn eval_f32(&self, pts: &[f32], n: usize) -> Result<FieldValues<f32>, String>;
    fn eval_f64(&self, pts: &[f64], n: usize) -> Result<FieldValues<f64>, String>;
}

/// A [`PointField`]'s values and gradients, or `None` where it cannot evaluate here.
pub type FieldValues<T> = Option<(Vec<T>, Vec<T>)>;

/// Values in the pass's output type.
#[derive(Debug)]
enum Buf {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// The posed hand as [`FusedHand::pose_in`] gives it: leaves that require grad when the
/// pose does.
pub struct FieldPosed {
    /// `[..., V, 3]`
    pub vertices: Tensor,
    /// `[..., 16, 3]`
    pub joints: Tensor,
    /// `[..., V]`: the field at each vertex (empty from [`FusedHand::pose`]).
    pub values: Tensor,
}

/// One pose's kinematic chain: each joint's local rotation, world rotation and world
/// position.
struct Chain {
    local: [M3; NUM_JOINTS],
    world: [M3; NUM_JOINTS],
    t: [V3; NUM_JOINTS],
}

impl FusedHand {
    /// The fused pass of `model` at its mean shape, or `None` where the model has pose
    /// blend shapes (real MANO: its pose-dependent offsets are a dense matrix product,
    /// which libtorch's layer keeps). `flat_hand_mean` as [`crate::HandLayer::new`].
    pub fn new(model: &HandModel, flat_hand_mean: bool) -> Result<Option<Self>, ManoError> {
        model.validate()?;
        if model.posedirs.is_some() {
            return Ok(None);
        }
        let v = model.num_vertices();
        let mut start = Vec::with_capacity(v + 1);
        let (mut joint, mut weight) = (Vec::new(), Vec::new());
        start.push(0);
        for row in model.weights.chunks_exact(NUM_JOINTS) {
            for (j, &w) in row.iter().enumerate() {
                if w != 0.0 {
                    joint.push(j);
                    weight.push(w);
                }
            }
            start.push(joint.len());
        }
        let mut j_rest = [[0.0; 3]; NUM_JOINTS];
        for (j, r) in j_rest.iter_mut().enumerate() {
            let row = &model.j_regressor[j * v..(j + 1) * v];
            for (w, p) in row.iter().zip(&model.v_template) {
                for k in 0..3 {
                    r[k] += w * p[k];
                }
            }
        }
        let groups = groups(&start, &joint, &weight, &model.v_template);
        Ok(Some(Self {
            start,
            joint,
            weight,
            rest: model.v_template.clone(),
            groups,
            j_rest,
            mean: (!flat_hand_mean).then_some(model.hands_mean),
        }))
    }

    pub fn num_vertices(&self) -> usize {
        self.rest.len()
    }

    fn chain(&self, pose: &[f64]) -> Chain {
        let mut local = [[[0.0; 3]; 3]; NUM_JOINTS];
        for (j, r) in local.iter_mut().enumerate() {
            *r = rodrigues(self.axis_angle(pose, j));
        }
        let mut world = local;
        let mut t = [[0.0; 3]; NUM_JOINTS];
        t[0] = self.j_rest[0];
        for j in 1..NUM_JOINTS {
            let p = PARENTS[j] as usize;
            world[j] = mul(&world[p], &local[j]);
            let d = sub(self.j_rest[j], self.j_rest[p]);
            t[j] = add(apply(&world[p], d), t[p]);
        }
        Chain { local, world, t }
    }

    fn axis_angle(&self, pose: &[f64], j: usize) -> V3 {
        let mut a = [pose[3 + 3 * j], pose[4 + 3 * j], pose[5 + 3 * j]];
        if j > 0
            && let Some(m) = &self.mean
        {
            for k in 0..3 {
                a[k] += m[3 * (j - 1) + k];
            }
        }
        a
    }

    /// Posed vertices (`V × 3`) and joints (`16 × 3`) of one 51-value pose.
    fn forward_one<T: Real>(&self, pose: &[f64], verts: &mut [T], joints: &mut [T]) {
        let c = self.chain(pose);
        let tr = [pose[0], pose[1], pose[2]];
        // Each joint's skinning transform x ↦ G·x + a, a = t − G·J_rest.
        let a: [V3; NUM_JOINTS] =
            std::array::from_fn(|j| sub(c.t[j], apply(&c.world[j], self.j_rest[j])));
        self.skin(&c.world, &a, tr, verts);
        for (j, out) in joints.chunks_exact_mut(3).enumerate() {
            for k in 0..3 {
                out[k] = T::from_f64(c.t[j][k] + tr[k]);
            }
        }
    }

    /// The posed vertices `verts` (`V × 3`): Σ_j w_j·(G_j·r + a_j) + transl per vertex,
    /// its terms summed in ascending joint order from zero — per lane the arithmetic of
    /// the per-vertex loop this replaced, so the same bits — compiled for the widest
    /// vector unit the CPU has (no fused multiply-adds on any path).
    fn skin<T: Real>(
        &self,
        world: &[M3; NUM_JOINTS],
        a: &[V3; NUM_JOINTS],
        tr: V3,
        verts: &mut [T],
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F, checked just above.
                return unsafe { self.skin_avx512(world, a, tr, verts) };
            }
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2, checked just above.
                return unsafe { self.skin_avx2(world, a, tr, verts) };
            }
        }
        self.skin_lanes(world, a, tr, verts)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn skin_avx512<T: Real>(
        &self,
        world: &[M3; NUM_JOINTS],
        a: &[V3; NUM_JOINTS],
        tr: V3,
        verts: &mut [T],
    ) {
        self.skin_lanes(world, a, tr, verts)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn skin_avx2<T: Real>(
        &self,
        world: &[M3; NUM_JOINTS],
        a: &[V3; NUM_JOINTS],
        tr: V3,
        verts: &mut [T],
    ) {
        self.skin_lanes(world, a, tr, verts)
    }

    #[inline(always)]
    fn skin_lanes<T: Real>(
        &self,
        world: &[M3; NUM_JOINTS],
        a: &[V3; NUM_JOINTS],
        tr: V3,
        verts: &mut [T],
    ) {
        for g in &self.groups {
            let n = g.joints.len();
            for (b, (ids, r)) in g.ids.iter().zip(&g.rest).enumerate() {
                let mut x = [[0.0; LANES]; 3];
                for (s, &j) in g.joints.iter().enumerate() {
                    let (m, aj, w) = (&world[j], a[j], &g.weights[b * n + s]);
                    for k in 0..3 {
                        for l in 0..LANES {
                            let y = m[k][0] * r[0][l] + m[k][1] * r[1][l] + m[k][2] * r[2][l];
                            x[k][l] += w[l] * (y + aj[k]);
                        }
                    }
                }
                for (l, &v) in ids.iter().enumerate() {
                    if v == usize::MAX {
                        break;
                    }
                    for k in 0..3 {
                        verts[3 * v + k] = T::from_f64(x[k][l] + tr[k]);
                    }
                }
            }
        }
    }

    /// ∂L/∂pose (51 values) of one pose from ∂L/∂vertices (`V × 3`) and ∂L/∂joints.
    fn backward_one<T: Real>(&self, pose: &[f64], gv: &[T], gj: &[T], out: &mut [f64]) {
        let c = self.chain(pose);
        let mut g_world = [[[0.0; 3]; 3]; NUM_JOINTS];
        let mut g_a = [[0.0; 3]; NUM_JOINTS];
        let mut g_tr = [0.0; 3];
        for (v, g) in gv.chunks_exact(3).enumerate() {
            let r = self.rest[v];
            let g = [g[0].to_f64(), g[1].to_f64(), g[2].to_f64()];
            for k in 0..3 {
                g_tr[k] += g[k];
            }
            for i in self.start[v]..self.start[v + 1] {
                let (j, w) = (self.joint[i], self.weight[i]);
                for k in 0..3 {
                    let wg = w * g[k];
                    g_a[j][k] += wg;
                    for m in 0..3 {
                        g_world[j][k][m] += wg * r[m];
                    }
                }
            }
        }
        // a = t − G·J_rest; joints = t + transl.
        let mut g_t = [[0.0; 3]; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            for k in 0..3 {
                let gj = gj[3 * j + k].to_f64();
                g_tr[k] += gj;
                g_t[j][k] = g_a[j][k] + gj;
                for m in 0..3 {
                    g_world[j][k][m] -= g_a[j][k] * self.j_rest[j][m];
                }
            }
        }
        // The chain, leaves first: G_j = G_p·R_j, t_j = G_p·(J_j − J_p) + t_p.
        let mut g_local = [[[0.0; 3]; 3]; NUM_JOINTS];
        for j in (1..NUM_JOINTS).rev() {
            let p = PARENTS[j] as usize;
            let d = sub(self.j_rest[j], self.j_rest[p]);
            g_local[j] = mul_tn(&c.world[p], &g_world[j]);
            let back = mul_nt(&g_world[j], &c.local[j]);
            for k in 0..3 {
                for m in 0..3 {
                    g_world[p][k][m] += back[k][m] + g_t[j][k] * d[m];
                }
                g_t[p][k] += g_t[j][k];
            }
        }
        g_local[0] = g_world[0];
        out[..3].copy_from_slice(&g_tr);
        for j in 0..NUM_JOINTS {
            let g = rodrigues_backward(self.axis_angle(pose, j), &g_local[j]);
            out[3 + 3 * j..6 + 3 * j].copy_from_slice(&g);
        }
    }

    /// Posed vertices (`n × V × 3`) and joints (`n × 16 × 3`) of `n` poses (`n × 51`).
    pub fn forward<T: Real>(&self, poses: &[f64]) -> (Vec<T>, Vec<T>) {
        let (n, v) = (poses.len() / POSE, self.num_vertices());
        let mut verts = vec![T::default(); n * v * 3];
        let mut joints = vec![T::default(); n * NUM_JOINTS * 3];
        let work = |((p, x), j): ((&[f64], &mut [T]), &mut [T])| self.forward_one(p, x, j);
        if n * v < PARALLEL_FROM {
            poses
                .chunks_exact(POSE)
                .zip(verts.chunks_exact_mut(3 * v))
                .zip(joints.chunks_exact_mut(3 * NUM_JOINTS))
                .for_each(work);
        } else {
            poses
                .par_chunks_exact(POSE)
                .zip(verts.par_chunks_exact_mut(3 * v))
                .zip(joints.par_chunks_exact_mut(3 * NUM_JOINTS))
                .for_each(work);
        }
        (verts, joints)
    }

    /// ∂L/∂poses (`n × 51`) from ∂L/∂vertices (`n × V × 3`) and ∂L/∂joints
    /// (`n × 16 × 3`) at `poses`.
    pub fn backward<T: Real>(&self, poses: &[f64], gv: &[T], gj: &[T]) -> Vec<f64> {
        let (n, v) = (poses.len() / POSE, self.num_vertices());
        let mut out = vec![0.0; n * POSE];
        let (pv, pj) = (3 * v, 3 * NUM_JOINTS);
        let work = |(i, o): (usize, &mut [f64])| {
            let p = &poses[i * POSE..(i + 1) * POSE];
            self.backward_one(p, &gv[i * pv..(i + 1) * pv], &gj[i * pj..(i + 1) * pj], o);
        };
        if n * v < PARALLEL_FROM {
            out.chunks_exact_mut(POSE).enumerate().for_each(work);
        } else {
            out.par_chunks_exact_mut(POSE).enumerate().for_each(work);
        }
        out
    }

    /// The pass on poses `[..., 51]` (any CPU tensor; outputs in `kind`): vertices
    /// `[..., V, 3]` and joints `[..., 16, 3]` as leaves that require grad when `pose`
    /// does, and what [`Deferred::backward`] needs to carry their gradients on to `pose`.
    pub fn pose(&self, pose: &Tensor, kind: Kind) -> Result<(Tensor, Tensor, Deferred), ManoError> {
        let (posed, deferred) =
            self.pass(pose, kind, None)?
                .ok_or_else(|| ManoError::InvalidInput {
                    what: "the hand pass".into(),
                    message: "no field was asked for, yet none could be evaluated".into(),
                })?;
        Ok((posed.vertices, posed.joints, deferred))
    }

    /// [`Self::pose`] with `field` evaluated at the posed vertices in the same pass (no
    /// tensor round trip, no autograd nodes for it): the field's values are a third
    /// leaf, and [`Deferred::backward`] adds their gradient times the field's to the
    /// vertices'. Row b of the field answers the poses `pose[b, ...]`. `None` where the
    /// field cannot evaluate here (then use [`Self::pose`] and the field's own lookup).
    pub fn pose_in(
        &self,
        pose: &Tensor,
        kind: Kind,
        field: &dyn PointField,
    ) -> Result<Option<(FieldPosed, Deferred)>, ManoError> {
        self.pass(pose, kind, Some(field))
    }

    /// [`Self::pose`] and [`Self::pose_in`]: the outputs written in their own type (no
    /// conversion pass over the vertices); `values` is empty without a field.
    fn pass(
        &self,
        pose: &Tensor,
        kind: Kind,
        field: Option<&dyn PointField>,
    ) -> Result<Option<(FieldPosed, Deferred)>, ManoError> {
        let s = pose.size();
        let rows_ok = field.is_none() || s.len() >= 2;
        if !rows_ok || s.last() != Some(&(POSE as i64)) || pose.device() != Device::Cpu {
            return Err(ManoError::Shape {
                what: "pose on the CPU (transl, global_orient, hand_pose; rows first with a field)",
                expected: format!("[..., {POSE}]"),
                got: s,
            });
        }
        let lead = &s[..s.len() - 1];
        let pose_values: Vec<f64> = read(pose, "pose")?;
        let nv = self.num_vertices();
        let rows = s.first().map_or(1, |&r| r.max(1) as usize);
        let per_row = pose_values.len() / POSE / rows * nv;
        let err = |message: String| ManoError::InvalidInput {
            what: "the field at the posed vertices".into(),
            message,
        };
        let out = if kind == Kind::Float {
            self.outputs::<f32>(&pose_values, field, per_row)
        } else {
            self.outputs::<f64>(&pose_values, field, per_row)
        };
        let Some((verts, joints, dist, grad)) = out.map_err(err)? else {
            return Ok(None);
        };
        let grad_on = pose.requires_grad();
        let leaf = |t: Tensor, tail: &[i64]| {
            t.to_kind(kind)
                .view([lead, tail].concat().as_slice())
                .set_requires_grad(grad_on)
        };
        let values = match field {
            Some(_) => leaf(dist, &[nv as i64]),
            None => dist.to_kind(kind),
        };
        let posed = FieldPosed {
            vertices: leaf(verts, &[nv as i64, 3]),
            joints: leaf(joints, &[NUM_JOINTS as i64, 3]),
            values,
        };
        let deferred = Deferred {
            pose: pose.shallow_clone(),
            pose_values,
            vertices: posed.vertices.shallow_clone(),
            joints: posed.joints.shallow_clone(),
            field: field.map(|_| (posed.values.shallow_clone(), grad)),
        };
        Ok(Some((posed, deferred)))
    }

    /// The forward in `T` and, with a field, its values and gradients there, as tensors
    /// (the gradients kept for the backward); `None` where the field cannot evaluate.
    fn outputs<T: Output>(
        &self,
        pose_values: &[f64],
        field: Option<&dyn PointField>,
        per_row: usize,
    ) -> Result<Option<(Tensor, Tensor, Tensor, Buf)>, String> {
        let (v, j) = self.forward::<T>(pose_values);
        let (d, g) = match field {
            Some(f) => match T::eval(f, &v, per_row)? {
                Some(dg) => dg,
                None => return Ok(None),
            },
            None => (Vec::new(), Vec::new()),
        };
        let t = |x: &[T]| Tensor::from_slice(x);
        Ok(Some((t(&v), t(&j), t(&d), T::buf(g))))
    }
}

/// What the pass needs of its output type beyond arithmetic: the field's evaluation in
/// it, and a home for the field's gradient until the backward.
trait Output: Real {
    fn eval(field: &dyn PointField, pts: &[Self], n: usize) -> Result<FieldValues<Self>, String>;
    fn buf(g: Vec<Self>) -> Buf;
}

impl Output for f32 {
    fn eval(field: &dyn PointField, pts: &[f32], n: usize) -> Result<FieldValues<f32>, String> {
        field.eval_f32(pts, n)
    }
    fn buf(g: Vec<f32>) -> Buf {
        Buf::F32(g)
    }
}

impl Output for f64 {
    fn eval(field: &dyn PointField, pts: &[f64], n: usize) -> Result<FieldValues<f64>, String> {
        field.eval_f64(pts, n)
    }
    fn buf(g: Vec<f64>) -> Buf {
        Buf::F64(g)
    }
}

/// The part of [`FusedHand::pose`]'s pass the costs' backward cannot reach: run
/// [`Self::backward`] after it.
pub struct Deferred {
    pose: Tensor,
    /// The pose's values, read once in the forward.
    pose_values: Vec<f64>,
    vertices: Tensor,
    joints: Tensor,
    /// [`FusedHand::pose_in`]'s field values (a leaf) and the field's gradient there.
    field: Option<(Tensor, Buf)>,
}

impl Deferred {
    /// Turns the gradients the output leaves have gathered into the pose's and
    /// backpropagates them through whatever made the pose. Leaves no output used
    /// contribute nothing; a pose without grad is left alone.
    pub fn backward(self, hand: &FusedHand) -> Result<(), ManoError> {
        if !self.pose.requires_grad() {
            return Ok(());
        }
        let g = match &self.field {
            Some((_, Buf::F32(j))) => self.gradient::<f32>(hand, Some(j))?,
            Some((_, Buf::F64(j))) => self.gradient::<f64>(hand, Some(j))?,
            None if self.vertices.kind() == Kind::Float => self.gradient::<f32>(hand, None)?,
            None => self.gradient::<f64>(hand, None)?,
        };
        let g = Tensor::from_slice(&g)
            .to_kind(self.pose.kind())
            .view(self.pose.size().as_slice());
        (&self.pose * g).sum(self.pose.kind()).backward();
        Ok(())
    }

    /// ∂L/∂pose from the leaves' gradients, read in their own type; `jac`: the field's
    /// gradient at each vertex, where its values are a leaf too.
    fn gradient<T: Real>(
        &self,
        hand: &FusedHand,
        jac: Option<&[T]>,
    ) -> Result<Vec<f64>, ManoError> {
        let grad_of = |t: &Tensor, what: &str| -> Result<Option<Vec<T>>, ManoError> {
            let g = t.grad();
            if g.defined() {
                read(&g, what).map(Some)
            } else {
                Ok(None)
            }
        };
        let mut gv = grad_of(&self.vertices, "the vertices' gradient")?
            .unwrap_or_else(|| vec![T::default(); self.vertices.numel()]);
        if let (Some((values, _)), Some(jac)) = (&self.field, jac)
            && let Some(gd) = grad_of(values, "the field values' gradient")?
        {
            for ((g, j), d) in gv.chunks_exact_mut(3).zip(jac.chunks_exact(3)).zip(&gd) {
                let d = d.to_f64();
                for k in 0..3 {
                    g[k] = T::from_f64(g[k].to_f64() + d * j[k].to_f64());
                }
            }
        }
        let gj = grad_of(&self.joints, "the joints' gradient")?
            .unwrap_or_else(|| vec![T::default(); self.joints.numel()]);
        Ok(hand.backward(&self.pose_values, &gv, &gj))
    }
}

fn read<T: Real>(t: &Tensor, what: &str) -> Result<Vec<T>, ManoError> {
    let flat = t.detach().to_kind(T::KIND).contiguous().view([-1]);
    Vec::try_from(&flat).map_err(|e| ManoError::InvalidInput {
        what: what.into(),
        message: format!("reading the tensor: {e}"),
    })
}

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn apply(m: &M3, x: V3) -> V3 {
    std::array::from_fn(|r| m[r][0] * x[0] + m[r][1] * x[1] + m[r][2] * x[2])
}

fn mul(a: &M3, b: &M3) -> M3 {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..3).map(|k| a[r][k] * b[k][c]).sum()))
}

/// aᵀ·b.
fn mul_tn(a: &M3, b: &M3) -> M3 {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..3).map(|k| a[k][r] * b[k][c]).sum()))
}

/// a·bᵀ.
fn mul_nt(a: &M3, b: &M3) -> M3 {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..3).map(|k| a[r][k] * b[c][k]).sum()))
}

fn skew(d: V3) -> M3 {
    [[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]]
}

/// smplx's `batch_rodrigues` (the angle is ‖θ + 1e-8‖, the axis θ over it).
fn rodrigues(aa: V3) -> M3 {
    let u = aa.map(|x| x + 1e-8);
    let angle = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let k = skew(aa.map(|x| x / angle));
    let k2 = mul(&k, &k);
    let (s, c) = angle.sin_cos();
    std::array::from_fn(|r| {
        std::array::from_fn(|col| {
            f64::from(u8::from(r == col)) + s * k[r][col] + (1.0 - c) * k2[r][col]
        })
    })
}

/// ∂L/∂θ of [`rodrigues`] from ∂L/∂R.
fn rodrigues_backward(aa: V3, g: &M3) -> V3 {
    let u = aa.map(|x| x + 1e-8);
    let angle = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let d = aa.map(|x| x / angle);
    let k = skew(d);
    let k2 = mul(&k, &k);
    let (s, c) = angle.sin_cos();
    let dot = |a: &M3, b: &M3| {
        (0..3)
            .flat_map(|r| (0..3).map(move |q| a[r][q] * b[r][q]))
            .sum::<f64>()
    };
    // R = I + s·K + (1 − c)·K²: through the angle, and through K (d(K²) = dK·K + K·dK).
    let g_angle = c * dot(g, &k) + s * dot(g, &k2);
    let gkt = mul_nt(g, &k);
    let ktg = mul_tn(&k, g);
    let gk: M3 = std::array::from_fn(|r| {
        std::array::from_fn(|q| s * g[r][q] + (1.0 - c) * (gkt[r][q] + ktg[r][q]))
    });
    let g_d = [
        gk[2][1] - gk[1][2],
        gk[0][2] - gk[2][0],
        gk[1][0] - gk[0][1],
    ];
    // d = θ / angle, angle = ‖θ + ε‖.
    let gd_theta = g_d[0] * aa[0] + g_d[1] * aa[1] + g_d[2] * aa[2];
    std::array::from_fn(|i| {
        g_d[i] / angle - gd_theta * u[i] / (angle * angle * angle) + g_angle * u[i] / angle
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-vertex skinning loop the grouped forward replaced, kept as its reference.
    fn skin_per_vertex(
        h: &FusedHand,
        world: &[M3; NUM_JOINTS],
        a: &[V3; NUM_JOINTS],
        tr: V3,
    ) -> Vec<f64> {
        let mut out = Vec::with_capacity(3 * h.rest.len());
        for (v, &r) in h.rest.iter().enumerate() {
            let mut x = [0.0; 3];
            for i in h.start[v]..h.start[v + 1] {
                let (j, w) = (h.joint[i], h.weight[i]);
                let y = add(apply(&world[j], r), a[j]);
                for k in 0..3 {
                    x[k] += w * y[k];
                }
            }
            out.extend((0..3).map(|k| x[k] + tr[k]));
        }
        out
    }

    /// Every compiled form of the grouped skinning (portable; on x86-64 the AVX2 and
    /// AVX-512 ones the CPU has) writes the per-vertex loop's bits, in f64 and f32, for
    /// poses of every size and a zero joint; and every vertex once.
    #[test]
    fn grouped_skinning_gives_the_per_vertex_bits_on_every_path() {
        let h = FusedHand::new(crate::open_hand(), true)
            .expect("a valid model")
            .expect("no pose blend shapes");
        let blocks: usize = h.groups.iter().map(|g| g.ids.len()).sum();
        assert!(blocks * LANES >= h.rest.len() && h.groups.len() > 1);
        let mut rng = util::SplitMix(3);
        type Path = fn(&FusedHand, &[M3; NUM_JOINTS], &[V3; NUM_JOINTS], V3, &mut [f64]);
        type Path32 = fn(&FusedHand, &[M3; NUM_JOINTS], &[V3; NUM_JOINTS], V3, &mut [f32]);
        let mut paths: Vec<(&str, Path, Path32)> = vec![
            (
                "portable",
                |h, w, a, t, v| h.skin_lanes(w, a, t, v),
                |h, w, a, t, v| h.skin_lanes(w, a, t, v),
            ),
            (
                "dispatched",
                |h, w, a, t, v| h.skin(w, a, t, v),
                |h, w, a, t, v| h.skin(w, a, t, v),
            ),
        ];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                paths.push((
                    "avx2",
                    // SAFETY: the CPU has AVX2, checked above.
                    |h, w, a, t, v| unsafe { h.skin_avx2(w, a, t, v) },
                    |h, w, a, t, v| unsafe { h.skin_avx2(w, a, t, v) },
                ));
            }
            if std::is_x86_feature_detected!("avx512f") {
                paths.push((
                    "avx512",
                    // SAFETY: the CPU has AVX-512F, checked above.
                    |h, w, a, t, v| unsafe { h.skin_avx512(w, a, t, v) },
                    |h, w, a, t, v| unsafe { h.skin_avx512(w, a, t, v) },
                ));
            }
        }
        for trial in 0..20 {
            let mut pose = [0.0; POSE];
            for (i, p) in pose.iter_mut().enumerate() {
                let scale = if i < 3 {
                    0.1
                } else if i < 6 {
                    2.0
                } else {
                    1.0
                };
                *p = scale * (2.0 * rng.uniform() - 1.0);
            }
            if trial == 0 {
                pose[6..9].fill(0.0);
            }
            let c = h.chain(&pose);
            let a: [V3; NUM_JOINTS] =
                std::array::from_fn(|j| sub(c.t[j], apply(&c.world[j], h.j_rest[j])));
            let tr = [pose[0], pose[1], pose[2]];
            let want = skin_per_vertex(&h, &c.world, &a, tr);
            for (name, path, path32) in &paths {
                let mut got = vec![f64::NAN; want.len()];
                path(&h, &c.world, &a, tr, &mut got);
                let mut got32 = vec![f32::NAN; want.len()];
                path32(&h, &c.world, &a, tr, &mut got32);
                for i in 0..want.len() {
                    assert_eq!(
                        got[i].to_bits(),
                        want[i].to_bits(),
                        "{name}: coordinate {i}"
                    );
                    assert_eq!(
                        got32[i].to_bits(),
                        (want[i] as f32).to_bits(),
                        "{name}, f32: {i}"
                    );
                }
            }
        }
    }
}
