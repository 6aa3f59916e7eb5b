//! A robot hand as the planners' [`mano::DiffHand`]: points sampled on its solids, its
//! link origins and two palm markers as joints, its joint limits.

use mano::{DiffHand, ManoError, Posed};
use mesh::vec3::{add, dot, scale, sub};
use tch::{Device, Kind, Tensor};

use crate::{RobotHand, RobotHandError, RobotLayer};

/// Spacing of the points a [`PlanningHand`] samples on the solids, metres.
pub const PLANNING_SPACING: f64 = 0.008;

/// How far out of the palm the second palm marker sits, metres.
const MARKER: f64 = 0.01;

/// A robot hand for the planners.
///
/// Its "vertices" are points on every collision solid, [`PLANNING_SPACING`] apart (each
/// solid's [`mesh::TriMesh::surface_samples`], thinned per link to one per cell of that
/// size: 2 822 points on LEAP, whose fingertip meshes alone have 25 152 vertices, 1 873 on
/// Allegro; the open hand has 1 300 vertices); its "joints" are the links' origins followed by two markers rigidly on the
/// palm — its centre and a point 1 cm out along its normal ([`RobotHand::palm`]) — so
/// that [`DiffHand::palm`] is the palm's posed centre and normal. The wrist's
/// axis-angle turns the hand about the root frame's origin. Its pose bounds are the
/// joints' URDF limits (the wrist unbounded). It has no vertex normals (JTO's C_obj,
/// `jto.object_penetration`, is refused).
pub struct PlanningHand {
    layer: RobotLayer,
    links: i64,
    markers: Tensor,
    rest_joints: Tensor,
    limits: (Tensor, Tensor),
    /// Per point: its link.
    owner: Vec<usize>,
    /// Per point (rest, root frame): position.
    rest_points: Vec<[f64; 3]>,
    attraction: Vec<i64>,
    kind: Kind,
    device: Device,
}

impl PlanningHand {
    pub fn new(hand: &RobotHand, device: Device, kind: Kind) -> Result<Self, RobotHandError> {
        let palm = hand.palm()?;
        let fingers = hand.fingers()?;
        let points: Vec<Vec<[f64; 3]>> = hand
            .links
            .iter()
            .map(|l| {
                mesh::thin(
                    l.solids
                        .iter()
                        .flat_map(|s| s.mesh.surface_samples(PLANNING_SPACING)),
                    PLANNING_SPACING,
                )
            })
            .collect();
        let layer = RobotLayer::with_points(hand, &points, device, kind)?;
        let open = hand.open_pose();
        let rest = hand.link_frames(&vec![0.0; hand.num_dofs()]);
        let open_frames = hand.link_frames(&open);
        let mut owner = Vec::new();
        let mut rest_points = Vec::new();
        let mut open_points = Vec::new();
        for (i, pts) in points.iter().enumerate() {
            for &p in pts {
                owner.push(i);
                rest_points.push(rest[i].apply(p));
                open_points.push(open_frames[i].apply(p));
            }
        }
        // C_att's points: each finger's distal link (and what rides on it), on its
        // palmar half at the open pose.
        let mut attraction = Vec::new();
        for f in &fingers {
            let Some(&last) = f
                .links
                .iter()
                .filter(|&&i| hand.links[i].joint.is_some())
                .max_by_key(|&&i| depth(hand, i))
            else {
                continue;
            };
            let distal: Vec<usize> = f
                .links
                .iter()
                .copied()
                .filter(|&i| i == last || rides_on(hand, i, last))
                .collect();
            let ids: Vec<usize> = (0..owner.len())
                .filter(|&k| distal.contains(&owner[k]))
                .collect();
            let n = ids.len().max(1) as f64;
            let c = ids
                .iter()
                .fold([0.0; 3], |a, &k| add(a, scale(open_points[k], 1.0 / n)));
            attraction.extend(
                ids.into_iter()
                    .filter(|&k| dot(sub(open_points[k], c), palm.normal) > 0.0)
                    .map(|k| k as i64),
            );
        }
        let t = |v: &[f64]| Tensor::from_slice(v).to_kind(kind).to_device(device);
        let markers =
            t(&[palm.centre, add(palm.centre, scale(palm.normal, MARKER))].concat()).view([2, 3]);
        let origins: Vec<f64> = rest.iter().flat_map(|f| f.t).collect();
        let rest_joints = Tensor::cat(&[t(&origins).view([-1, 3]), markers.shallow_clone()], 0);
        let mut lo = vec![f64::NEG_INFINITY; 6];
        let mut hi = vec![f64::INFINITY; 6];
        for &j in &hand.dofs {
            lo.push(hand.joints[j].lower);
            hi.push(hand.joints[j].upper);
        }
        Ok(Self {
            layer,
            links: hand.links.len() as i64,
            markers,
            rest_joints,
            limits: (t(&lo), t(&hi)),
            owner,
            rest_points,
            attraction,
            kind,
            device,
        })
    }

    /// The points' count, V.
    pub fn num_points(&self) -> usize {
        self.owner.len()
    }

    /// Each point's link ([`RobotHand::links`] index).
    pub fn owners(&self) -> &[usize] {
        &self.owner
    }

    /// The points at zero angles and the identity wrist, root frame.
    pub fn rest_points(&self) -> &[[f64; 3]] {
        &self.rest_points
    }

    /// The points JTO's attraction term pulls to the surface: each finger's distal
    /// link's palmar half.
    pub fn attraction(&self) -> Tensor {
        Tensor::from_slice(&self.attraction)
    }
}

fn depth(hand: &RobotHand, mut i: usize) -> usize {
    let mut d = 0;
    while let Some(p) = hand.links[i].parent {
        d += 1;
        i = p;
    }
    d
}

/// Whether link `i` hangs from `on` by fixed joints only.
fn rides_on(hand: &RobotHand, mut i: usize, on: usize) -> bool {
    while hand.links[i].joint.is_none() {
        match hand.links[i].parent {
            Some(p) if p == on => return true,
            Some(p) => i = p,
            None => return false,
        }
    }
    false
}

impl DiffHand for PlanningHand {
    fn kind(&self) -> Kind {
        self.kind
    }
    fn device(&self) -> Device {
        self.device
    }
    fn pose_dim(&self) -> i64 {
        self.layer.pose_dim()
    }
    fn pose(&self, pose: &Tensor) -> Result<Posed, ManoError> {
        let size = pose.size();
        let p = self.layer.pose_dim();
        if size.last() != Some(&p) {
            return Err(ManoError::Shape {
                what: "robot-hand pose",
                expected: format!("[..., {p}]"),
                got: size,
            });
        }
        let lead = &size[..size.len() - 1];
        let out =
            self.layer
                .forward(&pose.reshape([-1, p]))
                .map_err(|e| ManoError::InvalidInput {
                    what: "robot-hand pose".into(),
                    message: e.to_string(),
                })?;
        // The palm markers ride on the root link (link 0).
        let r0 = out.rotations.select(1, 0);
        let t0 = out.translations.select(1, 0);
        let m = self.markers.unsqueeze(0).matmul(&r0.transpose(1, 2)) + t0.unsqueeze(1);
        let joints = Tensor::cat(&[out.translations, m], 1);
        let shape = |tail: &[i64]| [lead, tail].concat();
        Ok(Posed {
            vertices: out.vertices.reshape(shape(&[-1, 3])),
            joints: joints.reshape(shape(&[self.links + 2, 3])),
        })
    }
    fn palm(&self, joints: &Tensor) -> (Tensor, Tensor) {
        let centre = joints.select(-2, self.links);
        let out = joints.select(-2, self.links + 1) - &centre;
        let norm = out.norm_scalaropt_dim(2, [-1], true).clamp_min(1e-12);
        (centre, out / norm)
    }
    fn rest_joints(&self) -> &Tensor {
        &self.rest_joints
    }
    fn wrist_centre(&self) -> Tensor {
        Tensor::zeros([3], (self.kind, self.device))
    }
    fn vertex_normals(&self, _vertices: &Tensor) -> Result<Tensor, ManoError> {
        Err(ManoError::InvalidInput {
            what: "a robot hand".into(),
            message: "its sampled points carry no normals: JTO's object term (jto.object_penetration) is not available for robot hands".into(),
        })
    }
    fn pose_limits(&self) -> Option<(Tensor, Tensor)> {
        Some((self.limits.0.shallow_clone(), self.limits.1.shallow_clone()))
    }
}
