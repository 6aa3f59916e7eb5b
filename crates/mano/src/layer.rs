//! MANO's forward pass on tch tensors, line by line as in smplx's `lbs`.

use tch::{Device, Kind, Tensor};

use crate::fused::FusedHand;
use crate::{HAND_POSE_DIM, HandModel, KEYPOINT_ORDER, ManoError, NUM_JOINTS, PARENTS};

/// Inputs of one forward pass. All tensors share leading dims `[...]` (e.g. `[B, T]`).
pub struct HandParams<'a> {
    /// `[..., 3]` translation, metres, added after skinning.
    pub transl: &'a Tensor,
    /// `[..., 3]` axis-angle of the wrist; the hand rotates about its rest wrist joint J0(β).
    pub global_orient: &'a Tensor,
    /// `[..., 45]` finger axis-angles θp (relative to `hands_mean` unless the layer is flat).
    pub hand_pose: &'a Tensor,
    /// `[..., K]` shape coefficients, K ≤ the model's `num_betas`; `None` = mean shape.
    pub betas: Option<&'a Tensor>,
}

/// Outputs, with the input's leading dims.
pub struct HandOutput {
    /// `[..., V, 3]` posed vertices, metres.
    pub vertices: Tensor,
    /// `[..., 16, 3]` posed joints in MANO order.
    pub joints: Tensor,
    /// `[..., 21, 3]` manopth's keypoints: joints plus fingertip vertices.
    pub keypoints: Tensor,
    /// `[..., 16, 3, 3]` and `[..., 16, 3]`: the rigid motion of each joint's frame,
    /// `x_posed = R_j · x_rest + t_j` (translation included) — what a rigid link bound
    /// to joint j does (physics, exports).
    pub joint_rotations: Tensor,
    pub joint_translations: Tensor,
}

/// A [`HandModel`] resident on one device, ready for batched forward passes.
///
/// The pass is MANO's exactly: v_shaped = T + S·β; J = 𝒥·v_shaped; R = Rodrigues(θ) with
/// ‖θ + 1e-8‖; v_posed = v_shaped + P·vec(R₁…₁₅ − I); world transforms along the
/// kinematic chain; linear blend skinning; then + transl.
#[derive(Debug)]
pub struct HandLayer {
    device: Device,
    kind: Kind,
    num_vertices: i64,
    v_template: Tensor,        // [V, 3]
    shapedirs: Option<Tensor>, // [V*3, NB]
    num_betas: i64,
    posedirs: Option<Tensor>,         // [3, 135, V]: per axis of the offsets
    j_regressor: Tensor,              // [16, V]
    j_rest: Tensor,                   // [16, 3]
    weights: Tensor,                  // [V, 16]
    hands_mean: Tensor,               // [45]
    hands_components: Option<Tensor>, // [K, 45]
    flat_hand_mean: bool,
    faces: Tensor,          // [F, 3] int64
    tip_ids: Tensor,        // [5] int64
    keypoint_order: Tensor, // [21] int64
    /// Joints grouped by depth in the tree: (joints, position of each one's parent in
    /// the previous group). The chain is composed one depth at a time (3 matmuls for
    /// MANO instead of 15).
    levels: Vec<(Tensor, Tensor)>,
    level_order_inverse: Tensor, // permutation from level-concatenated order to joint order
    parent_idx: Tensor,          // [16] each joint's parent (the wrist its own)
    /// +1 when the faces wind outward (the rest mesh's signed volume positive), else −1.
    outward: f64,
    /// The same pass written out on the CPU, where the model allows it
    /// ([`crate::fused`]).
    fused: Option<FusedHand>,
    /// `[N, 21]`: each skeleton point ([`HandLayer::skeleton`]) as weights of the 16
    /// joints and the 5 fingertip vertices.
    skeleton: Tensor,
}

/// Where on each bone [`HandLayer::skeleton`] puts its points (fractions from the
/// proximal end; the wrist itself is one more point). The segment to a fingertip
/// vertex, which lies on the surface, stops short of it.
const BONE_POINTS: [f64; 4] = [0.25, 0.5, 0.75, 1.0];
const TIP_POINTS: [f64; 3] = [0.25, 0.5, 0.75];

/// The skeleton's weights `[N, 21]` over (16 joints, 5 tips): the wrist, then per finger
/// (thumb first) its three bones from the wrist and the last one towards its tip.
fn skeleton_weights(device: Device, kind: Kind) -> Tensor {
    let mut rows: Vec<[f64; 21]> = Vec::new();
    let mut wrist = [0.0; 21];
    wrist[0] = 1.0;
    rows.push(wrist);
    for (f, finger) in crate::Finger::ALL.iter().enumerate() {
        let [a, b, c] = finger.joints();
        let chain = [0, a, b, c, 16 + f];
        for (s, pair) in chain.windows(2).enumerate() {
            let fractions: &[f64] = if s == 3 { &TIP_POINTS } else { &BONE_POINTS };
            for &t in fractions {
                let mut r = [0.0; 21];
                r[pair[0]] += 1.0 - t;
                r[pair[1]] += t;
                rows.push(r);
            }
        }
    }
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    tensor_f64(&flat, &[rows.len() as i64, 21], device, kind)
}

fn tensor_f64(data: &[f64], shape: &[i64], device: Device, kind: Kind) -> Tensor {
    Tensor::from_slice(data)
        .reshape(shape)
        .to_kind(kind)
        .to_device(device)
}

impl HandLayer {
    /// Uploads `model` to `device` in precision `kind` (`Float`, or `Double` for
    /// gradient checks). `flat_hand_mean = true` means θp = 0 is the flat rest hand
    /// (GRAB, TOCH); `false` adds the model's `hands_mean` (ContactPose fits).
    pub fn new(
        model: &HandModel,
        device: Device,
        kind: Kind,
        flat_hand_mean: bool,
    ) -> Result<Self, ManoError> {
        model.validate()?;
        let v = model.num_vertices() as i64;
        let vt: Vec<f64> = model.v_template.iter().flatten().copied().collect();
        let v_template = tensor_f64(&vt, &[v, 3], device, kind);
        let j_regressor = tensor_f64(&model.j_regressor, &[16, v], device, kind);
        let j_rest = j_regressor.matmul(&v_template);
        let weights = tensor_f64(&model.weights, &[v, 16], device, kind);
        let nb = model.num_betas as i64;
        let shapedirs = (nb > 0).then(|| tensor_f64(&model.shapedirs, &[v * 3, nb], device, kind));
        let posedirs = model.posedirs.as_ref().map(|p| {
            // MANO stores V × 3 × 135; split by axis so the blend needs no slicing later.
            tensor_f64(p, &[v, 3, 135], device, kind)
                .permute([1, 2, 0])
                .contiguous()
        });
        let hands_components = model.hands_components.as_ref().map(|c| {
            let k = (c.len() / HAND_POSE_DIM) as i64;
            tensor_f64(c, &[k, 45], device, kind)
        });
        let faces: Vec<i64> = model
            .faces
            .iter()
            .flatten()
            .map(|&i| i64::from(i))
            .collect();
        let faces = Tensor::from_slice(&faces)
            .reshape([-1, 3])
            .to_device(device);
        let tips: Vec<i64> = model.tip_ids.iter().map(|&i| i64::from(i)).collect();

        let mut depth = [0usize; NUM_JOINTS];
        for j in 1..NUM_JOINTS {
            depth[j] = depth[PARENTS[j] as usize] + 1;
        }
        let max_depth = depth.iter().copied().max().unwrap_or(0);
        let mut groups: Vec<Vec<usize>> = vec![Vec::new(); max_depth + 1];
        for j in 0..NUM_JOINTS {
            groups[depth[j]].push(j);
        }
        let mut levels = Vec::with_capacity(max_depth);
        for d in 1..=max_depth {
            let idx: Vec<i64> = groups[d].iter().map(|&j| j as i64).collect();
            let pos: Vec<i64> = groups[d]
                .iter()
                .map(|&j| {
                    let p = PARENTS[j] as usize;
                    groups[d - 1].iter().position(|&q| q == p).unwrap_or(0) as i64
                })
                .collect();
            levels.push((
                Tensor::from_slice(&idx).to_device(device),
                Tensor::from_slice(&pos).to_device(device),
            ));
        }
        let order: Vec<usize> = groups.iter().flatten().copied().collect();
        let mut inverse = vec![0i64; NUM_JOINTS];
        for (k, &j) in order.iter().enumerate() {
            inverse[j] = k as i64;
        }
        Ok(Self {
            device,
            kind,
            num_vertices: v,
            v_template,
            shapedirs,
            num_betas: nb,
            posedirs,
            j_regressor,
            j_rest,
            weights,
            hands_mean: tensor_f64(&model.hands_mean, &[45], device, kind),
            hands_components,
            flat_hand_mean,
            faces,
            tip_ids: Tensor::from_slice(&tips).to_device(device),
            keypoint_order: Tensor::from_slice(&KEYPOINT_ORDER).to_device(device),
            levels,
            level_order_inverse: Tensor::from_slice(&inverse).to_device(device),
            parent_idx: Tensor::from_slice(&PARENTS.map(|p| p.max(0))).to_device(device),
            outward: if model.rest_mesh().signed_volume() < 0.0 {
                -1.0
            } else {
                1.0
            },
            fused: match device {
                Device::Cpu => FusedHand::new(model, flat_hand_mean)?,
                _ => None,
            },
            skeleton: skeleton_weights(device, kind),
        })
    }

    /// The pass written out on the CPU ([`crate::fused`]): on a CPU layer of a model
    /// without pose blend shapes, else `None`.
    pub fn fused(&self) -> Option<&FusedHand> {
        self.fused.as_ref()
    }

    pub fn device(&self) -> Device {
        self.device
    }
    pub fn kind(&self) -> Kind {
        self.kind
    }
    pub fn num_vertices(&self) -> i64 {
        self.num_vertices
    }
    /// `[F, 3]` int64 triangles.
    pub fn faces(&self) -> &Tensor {
        &self.faces
    }
    /// Unit outward vertex normals of posed `vertices` (`[..., V, 3]` → `[..., V, 3]`):
    /// the area-weighted sum of the adjacent faces' normals, turned outward whatever the
    /// model's winding. Differentiable.
    pub fn vertex_normals(&self, vertices: &Tensor) -> Tensor {
        let size = vertices.size();
        let v = vertices.reshape([-1, self.num_vertices, 3]);
        let corner = |k: i64| v.index_select(1, &self.faces.select(1, k));
        let (a, b, c) = (corner(0), corner(1), corner(2));
        let n = (&b - &a).cross(&(&c - &a), -1) * self.outward;
        let mut acc = v.zeros_like();
        for k in 0..3 {
            acc = acc.index_add(1, &self.faces.select(1, k), &n);
        }
        let len = (acc.square().sum_dim_intlist(&[-1i64][..], true, acc.kind()) + 1e-24).sqrt();
        (acc / len).reshape(size.as_slice())
    }

    /// Points along the hand's bones, `[..., N, 3]` (N = 76), of posed joints
    /// `[..., 16, 3]` and vertices `[..., V, 3]`: the wrist, and for each finger (thumb
    /// first) four points on each of its bones from the wrist to its last joint and
    /// three towards its fingertip vertex — inside the flesh, where a thin wall the
    /// hand's surface vertices straddle still shows. Differentiable.
    pub fn skeleton(&self, joints: &Tensor, vertices: &Tensor) -> Tensor {
        let tips = vertices.index_select(-2, &self.tip_ids);
        let ends = Tensor::cat(&[joints, &tips.to_kind(joints.kind())], -2);
        self.skeleton.to_kind(ends.kind()).matmul(&ends)
    }

    /// `[16, 3]` rest joints of the mean shape.
    pub fn rest_joints(&self) -> &Tensor {
        &self.j_rest
    }

    /// θp from PCA coefficients `[..., K']` (K' ≤ the model's K): `coeffs · components[:K']`.
    /// The mean is not added here; the forward pass adds it when the layer is not flat.
    pub fn pca_to_hand_pose(&self, coeffs: &Tensor) -> Result<Tensor, ManoError> {
        let comps = self
            .hands_components
            .as_ref()
            .ok_or_else(|| ManoError::InvalidInput {
                what: "PCA hand pose".into(),
                message: "this hand model has no hands_components".into(),
            })?;
        let k = *coeffs.size().last().unwrap_or(&0);
        let kmax = comps.size()[0];
        if k < 1 || k > kmax {
            return Err(ManoError::Shape {
                what: "PCA coefficients",
                expected: format!("[..., K] with 1 ≤ K ≤ {kmax}"),
                got: coeffs.size(),
            });
        }
        Ok(coeffs.to_kind(self.kind).matmul(&comps.narrow(0, 0, k)))
    }

    fn check(
        &self,
        what: &'static str,
        t: &Tensor,
        last: i64,
        lead: Option<&[i64]>,
    ) -> Result<(), ManoError> {
        let s = t.size();
        let ok = s.last() == Some(&last) && lead.is_none_or(|l| s[..s.len() - 1] == *l);
        if ok {
            Ok(())
        } else {
            Err(ManoError::Shape {
                what,
                expected: match lead {
                    Some(l) => format!("{:?}", [l, &[last]].concat()),
                    None => format!("[..., {last}]"),
                },
                got: s,
            })
        }
    }

    /// [`Self::forward`] on the project's 51-value pose layout `[..., 51]`: translation
    /// (3), global orient (3), θp (45); mean shape.
    pub fn forward_pose(&self, pose: &Tensor) -> Result<HandOutput, ManoError> {
        self.check("pose (transl, global_orient, hand_pose)", pose, 51, None)?;
        self.forward(&HandParams {
            transl: &pose.narrow(-1, 0, 3),
            global_orient: &pose.narrow(-1, 3, 3),
            hand_pose: &pose.narrow(-1, 6, 45),
            betas: None,
        })
    }

    /// The forward pass. Shapes are checked (an error, never a panic); values are not
    /// (NaN in → NaN out: callers that take user input check finiteness first).
    pub fn forward(&self, p: &HandParams<'_>) -> Result<HandOutput, ManoError> {
        self.check("global_orient", p.global_orient, 3, None)?;
        let gs = p.global_orient.size();
        let lead = &gs[..gs.len() - 1];
        self.check("transl", p.transl, 3, Some(lead))?;
        self.check("hand_pose", p.hand_pose, 45, Some(lead))?;
        let n: i64 = lead.iter().product();
        let k = self.kind;
        let v = self.num_vertices;

        // Shape blend and rest joints.
        let (v_shaped, joints_rest) = match p.betas {
            Some(b) => {
                let nb = *b.size().last().unwrap_or(&0);
                let bs = b.size();
                if bs[..bs.len() - 1] != *lead || nb > self.num_betas || nb < 1 {
                    return Err(ManoError::Shape {
                        what: "betas",
                        expected: format!("{:?} + [K], 1 ≤ K ≤ {}", lead, self.num_betas),
                        got: bs,
                    });
                }
                let sd = self
                    .shapedirs
                    .as_ref()
                    .ok_or_else(|| ManoError::InvalidInput {
                        what: "betas".into(),
                        message: "this hand model has no shape space".into(),
                    })?;
                let b = b.reshape([n, nb]).to_kind(k);
                let v_shaped = &self.v_template
                    + b.matmul(&sd.narrow(1, 0, nb).transpose(0, 1))
                        .reshape([n, v, 3]); // [N,V,3]
                let j = self.j_regressor.matmul(&v_shaped); // [N,16,3]
                (v_shaped, j)
            }
            None => (self.v_template.unsqueeze(0), self.j_rest.unsqueeze(0)),
        };

        // Pose: [N, 16, 3] axis-angles → rotations [N, 16, 3, 3].
        // Out of place: on a view of a leaf that requires grad (a pose the caller
        // differentiates by) autograd refuses an in-place add.
        let hand_pose = p.hand_pose.reshape([n, 45]).to_kind(k);
        let hand_pose = if self.flat_hand_mean {
            hand_pose
        } else {
            hand_pose + &self.hands_mean
        };
        let full = Tensor::cat(&[p.global_orient.reshape([n, 3]).to_kind(k), hand_pose], 1);
        let rot = rodrigues(&full.reshape([n * 16, 3])).reshape([n, 16, 3, 3]);

        // Pose blend shapes from (R_j − I), j = 1..15, one axis at a time ([N, V] each).
        let feat = self.posedirs.as_ref().map(|_| {
            let eye = Tensor::eye(3, (k, self.device));
            (rot.narrow(1, 1, 15) - eye).reshape([n, 135])
        });
        let v_axes: Vec<Tensor> = (0..3)
            .map(|b| {
                let base = v_shaped.select(2, b);
                match (&self.posedirs, &feat) {
                    (Some(pd), Some(f)) => base + f.matmul(&pd.get(b)),
                    _ => base.expand([n, v], false),
                }
            })
            .collect();

        // Kinematic chain, one tree depth at a time.
        let joints_rest = joints_rest.expand([n, 16, 3], false);
        let rel = &joints_rest - joints_rest.index_select(1, &self.parent_idx); // [N,16,3]
        let rel = Tensor::cat(&[joints_rest.narrow(1, 0, 1), rel.narrow(1, 1, 15)], 1);
        let mut g_rot = vec![rot.narrow(1, 0, 1)]; // world rotations per level [N,L,3,3]
        let mut g_t = vec![joints_rest.narrow(1, 0, 1)]; // world translations [N,L,3]
        for (idx, pos) in &self.levels {
            let pr = g_rot
                .last()
                .map(|t| t.index_select(1, pos))
                .unwrap_or_else(|| rot.narrow(1, 0, 1));
            let pt = g_t
                .last()
                .map(|t| t.index_select(1, pos))
                .unwrap_or_else(|| joints_rest.narrow(1, 0, 1));
            let r_local = rot.index_select(1, idx);
            let t_local = rel.index_select(1, idx).unsqueeze(-1);
            g_t.push(pr.matmul(&t_local).squeeze_dim(-1) + pt);
            g_rot.push(pr.matmul(&r_local));
        }
        let g_rot = Tensor::cat(&g_rot, 1).index_select(1, &self.level_order_inverse); // [N,16,3,3]
        let g_t = Tensor::cat(&g_t, 1).index_select(1, &self.level_order_inverse); // [N,16,3]
        let joints = g_t.shallow_clone();
        // Relative transforms: move rest joints to the origin first.
        let a_t = &g_t - g_rot.matmul(&joints_rest.unsqueeze(-1)).squeeze_dim(-1); // [N,16,3]

        // Linear blend skinning, x = Σ_j w_j (R_j v + t_j) = Σ_b (Σ_j w_j R_j,:b) v_b + Σ_j w_j t_j:
        // one GEMM per column of the joints' 3×4 transforms, then elementwise. (A batched
        // matmul of N·V 3×3 matrices, a sum over a last axis of 3, or slicing one [N,V,12]
        // product are each several times slower on the CPU, forward or backward.)
        // Vertex-major ([V, N, 3]) so each blend is one large GEMM, not N small ones.
        let blend = |g: &Tensor| {
            self.weights
                .matmul(&g.permute([1, 0, 2]).reshape([16, n * 3]))
                .view([v, n, 3])
        };
        let verts = v_axes.iter().enumerate().fold(blend(&a_t), |x, (b, vb)| {
            x + blend(&g_rot.select(3, b as i64)) * vb.transpose(0, 1).unsqueeze(-1)
        });
        let verts = verts.permute([1, 0, 2]);

        let transl = p.transl.reshape([n, 1, 3]).to_kind(k);
        let verts = verts + &transl;
        let joints = joints + &transl;
        let link_t = a_t + &transl;
        let tips = verts.index_select(1, &self.tip_ids);
        let keypoints = Tensor::cat(&[&joints, &tips], 1).index_select(1, &self.keypoint_order);

        let shape = |tail: &[i64]| [lead, tail].concat();
        Ok(HandOutput {
            vertices: verts.reshape(shape(&[v, 3])),
            joints: joints.reshape(shape(&[16, 3])),
            keypoints: keypoints.reshape(shape(&[21, 3])),
            joint_rotations: g_rot.reshape(shape(&[16, 3, 3])),
            joint_translations: link_t.reshape(shape(&[16, 3])),
        })
    }

    /// Palm centre and unit palm normal from joints `[..., 16, 3]` → (`[..., 3]`, `[..., 3]`).
    /// Same formula as [`HandModel::palm_of`]; differentiable.
    pub fn palm(joints: &Tensor) -> (Tensor, Tensor) {
        let dev = joints.device();
        let idx = Tensor::from_slice(&[0i64, 1, 4, 7, 10]).to_device(dev);
        let centre = joints
            .index_select(-2, &idx)
            .mean_dim(-2, false, joints.kind());
        let w = joints.select(-2, 0);
        let a = joints.select(-2, 1) - &w;
        let b = joints.select(-2, 7) - &w;
        let n = a.cross(&b, -1);
        let norm = n.norm_scalaropt_dim(2, [-1], true).clamp_min(1e-12);
        (centre, n / norm)
    }
}

/// Axis-angle `[M, 3]` → rotation matrices `[M, 3, 3]`, as smplx's `batch_rodrigues`
/// (the 1e-8 inside the norm keeps the gradient finite at zero).
pub fn rodrigues(aa: &Tensor) -> Tensor {
    let angle = (aa + 1e-8).norm_scalaropt_dim(2, [1], true); // [M,1]
    let dir = aa / &angle;
    let cos = angle.cos().unsqueeze(-1); // [M,1,1]
    let sin = angle.sin().unsqueeze(-1);
    let (rx, ry, rz) = (dir.select(1, 0), dir.select(1, 1), dir.select(1, 2));
    let zeros = rx.zeros_like();
    let kmat = Tensor::stack(
        &[
            &zeros,
            &(-&rz),
            &ry,
            &rz,
            &zeros,
            &(-&rx),
            &(-&ry),
            &rx,
            &zeros,
        ],
        1,
    )
    .reshape([-1, 3, 3]);
    let eye = Tensor::eye(3, (aa.kind(), aa.device())).unsqueeze(0);
    eye + &sin * &kmat + (1.0 - cos) * kmat.matmul(&kmat)
}
