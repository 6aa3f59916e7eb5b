//! The forward kinematics on tch: batched over poses, differentiable in the pose.

use tch::{Device, Kind, Tensor};

use crate::{RobotHand, RobotHandError};

/// What [`RobotLayer::forward`] returns for a batch of `B` poses.
#[derive(Debug)]
pub struct Forward {
    /// Every link's world rotation, `[B, L, 3, 3]` (link order of [`RobotHand::links`]).
    pub rotations: Tensor,
    /// Every link's world origin, `[B, L, 3]`.
    pub translations: Tensor,
    /// Every solid's vertices in the world, `[B, V, 3]`, in the order of
    /// [`RobotHand::vertices_at`].
    pub vertices: Tensor,
}

/// A link's constants on the device.
struct LinkConsts {
    parent: Option<usize>,
    origin_r: Tensor,
    origin_t: Tensor,
    /// `(joint index, K, K²)` of the axis' cross-product matrix.
    joint: Option<(usize, Tensor, Tensor)>,
    /// The solids' vertices in the link frame, `[n, 3]` (`None` when it has none).
    vertices: Option<Tensor>,
}

/// A robot hand's kinematics on one device and float kind.
pub struct RobotLayer {
    links: Vec<LinkConsts>,
    /// Per joint: `Some((dof column, 1, 0))`, or its mimic's `(column of the followed
    /// joint's dof, multiplier, offset)`.
    angle_of: Vec<(usize, f64, f64)>,
    dofs: usize,
    kind: Kind,
    device: Device,
}

impl RobotLayer {
    /// The layer posing every solid's vertices ([`RobotHand::vertices_at`]'s order).
    pub fn new(hand: &RobotHand, device: Device, kind: Kind) -> Self {
        let points: Vec<Vec<[f64; 3]>> = hand
            .links
            .iter()
            .map(|l| {
                l.solids
                    .iter()
                    .flat_map(|s| s.mesh.vertices.iter().copied())
                    .collect()
            })
            .collect();
        Self::build(hand, &points, device, kind)
    }

    /// The layer posing `points[i]` (link `i`'s frame) for every link instead: link by
    /// link, in link order.
    pub fn with_points(
        hand: &RobotHand,
        points: &[Vec<[f64; 3]>],
        device: Device,
        kind: Kind,
    ) -> Result<Self, RobotHandError> {
        if points.len() != hand.links.len() {
            return Err(RobotHandError::Input(format!(
                "{}: {} point sets for {} links",
                hand.path.display(),
                points.len(),
                hand.links.len()
            )));
        }
        Ok(Self::build(hand, points, device, kind))
    }

    fn build(hand: &RobotHand, points: &[Vec<[f64; 3]>], device: Device, kind: Kind) -> Self {
        let mat = |m: [[f64; 3]; 3]| {
            Tensor::from_slice(&m.concat())
                .view([3, 3])
                .to_kind(kind)
                .to_device(device)
        };
        let links = hand
            .links
            .iter()
            .zip(points)
            .map(|(l, pts)| {
                let joint = l.joint.map(|j| {
                    let [x, y, z] = hand.joints[j].axis;
                    let k = mat([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]);
                    let k2 = k.matmul(&k);
                    (j, k, k2)
                });
                let flat: Vec<f64> = pts.iter().flatten().copied().collect();
                let vertices = (!flat.is_empty()).then(|| {
                    Tensor::from_slice(&flat)
                        .view([-1, 3])
                        .to_kind(kind)
                        .to_device(device)
                });
                LinkConsts {
                    parent: l.parent,
                    origin_r: mat(l.origin.r),
                    origin_t: Tensor::from_slice(&l.origin.t)
                        .to_kind(kind)
                        .to_device(device),
                    joint,
                    vertices,
                }
            })
            .collect();
        let column = |j: usize| hand.dofs.iter().position(|&d| d == j).unwrap_or(0);
        let angle_of = hand
            .joints
            .iter()
            .enumerate()
            .map(|(j, joint)| match joint.mimic {
                Some((o, m, off)) => (column(o), m, off),
                None => (column(j), 1.0, 0.0),
            })
            .collect();
        Self {
            links,
            angle_of,
            dofs: hand.num_dofs(),
            kind,
            device,
        }
    }

    /// Values per pose: wrist translation 3, axis-angle 3, the degrees of freedom.
    pub fn pose_dim(&self) -> i64 {
        6 + self.dofs as i64
    }

    /// Links and vertices of `pose` (`[B, 6 + dof]`): the wrist's rotation `R(orient)` and
    /// translation place the root link; each child is its parent's frame, then its
    /// joint's origin, then the rotation about its axis by its angle.
    pub fn forward(&self, pose: &Tensor) -> Result<Forward, RobotHandError> {
        let size = pose.size();
        if size.len() != 2 || size[1] != self.pose_dim() {
            return Err(RobotHandError::Input(format!(
                "a robot-hand pose batch must be [B, {}], got {size:?}",
                self.pose_dim()
            )));
        }
        let pose = pose.to_kind(self.kind).to_device(self.device);
        let b = size[0];
        let transl = pose.narrow(1, 0, 3);
        let root_r = mano::layer::rodrigues(&pose.narrow(1, 3, 3));
        let q = pose.narrow(1, 6, self.dofs as i64);
        let mut rots: Vec<Tensor> = Vec::with_capacity(self.links.len());
        let mut trans: Vec<Tensor> = Vec::with_capacity(self.links.len());
        let mut verts: Vec<Tensor> = Vec::new();
        for l in &self.links {
            let mut local = l.origin_r.unsqueeze(0).expand([b, 3, 3], false);
            if let Some((j, k, k2)) = &l.joint {
                let (col, m, off) = self.angle_of[*j];
                let angle = (q.select(1, col as i64) * m + off).view([b, 1, 1]);
                let turn = Tensor::eye(3, (self.kind, self.device)).unsqueeze(0)
                    + angle.sin() * k.unsqueeze(0)
                    + (1.0 - angle.cos()) * k2.unsqueeze(0);
                local = local.matmul(&turn);
            }
            let (pr, pt) = match l.parent {
                Some(p) => (rots[p].shallow_clone(), trans[p].shallow_clone()),
                None => (root_r.shallow_clone(), transl.shallow_clone()),
            };
            let r = pr.matmul(&local);
            let t = pr.matmul(&l.origin_t.view([1, 3, 1])).squeeze_dim(-1) + pt;
            if let Some(v) = &l.vertices {
                // [B, n, 3] = v · Rᵀ + t
                verts.push(v.unsqueeze(0).matmul(&r.transpose(1, 2)) + t.unsqueeze(1));
            }
            rots.push(r);
            trans.push(t);
        }
        Ok(Forward {
            rotations: Tensor::stack(&rots, 1),
            translations: Tensor::stack(&trans, 1),
            vertices: Tensor::cat(&verts, 1),
        })
    }
}
