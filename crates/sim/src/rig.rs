//! The articulated hand the physics drives: links with convex pieces, a tree of hinges,
//! and per-frame link poses — one description for MANO-topology hands ([`HandRig::new`]:
//! 16 links on ball joints) and URDF robot hands ([`RobotRig`]: the root and every link
//! on a revolute joint).
//!
//! Every link pose is a rigid motion from the *rest* pose (`x_world = R · x_rest + t`),
//! so a body's local coordinates are rest coordinates: pieces, anchors and motor frames
//! are all given at rest and never change.

use mesh::vec3;
use robot_hand::{RobotHand, Transform};
use serde::Serialize;

use crate::SimError;

/// The rigid motion of one link: `x_world = rotation · x_rest + translation`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LinkPose {
    /// Row-major rotation matrix.
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
}

impl LinkPose {
    /// `rotation · x + translation`: a point at rest moved with the link.
    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        vec3::add(vec3::mat_vec(&self.rotation, x), self.translation)
    }
}

/// Every link's pose of one hand pose, in the rig's link order.
pub type HandFrame = Vec<LinkPose>;

/// Link poses from flattened row-major rotations and translations (`[N, L, 3, 3]` and
/// `[N, L, 3]` for N hand poses of `links` links, e.g. the MANO layer's
/// `joint_rotations` and `joint_translations` with L = 16).
pub fn hand_frames(
    rotations: &[f64],
    translations: &[f64],
    links: usize,
) -> Result<Vec<HandFrame>, SimError> {
    let j = links.max(1);
    let n = translations.len() / (3 * j);
    if rotations.len() != n * j * 9 || translations.len() != n * j * 3 {
        return Err(SimError::Input(format!(
            "link poses: {} rotation and {} translation values do not make whole [N, {j}] frames",
            rotations.len(),
            translations.len()
        )));
    }
    Ok((0..n)
        .map(|i| {
            (0..j)
                .map(|k| {
                    let (r, t) = (
                        &rotations[(i * j + k) * 9..],
                        &translations[(i * j + k) * 3..],
                    );
                    LinkPose {
                        rotation: [0, 1, 2].map(|a| [0, 1, 2].map(|b| r[a * 3 + b])),
                        translation: [t[0], t[1], t[2]],
                    }
                })
                .collect()
        })
        .collect())
}

/// How a link hangs from its parent in the PD hand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Hinge {
    /// A ball joint (MANO's finger joints): three motors about the frame's columns —
    /// flexion, abduction, twist — with `sim.finger_stiffness` and
    /// `sim.finger_lateral_stiffness`; the squeeze turns it about flexion.
    Spherical,
    /// A revolute joint about the frame's first column (a robot's joint axis, turned so
    /// that a positive angle closes the hand where `closes`): one motor with
    /// `sim.finger_stiffness` and the joint's own torque bound `effort` (N·m, the
    /// URDF's). `range` is the joint's limits in that orientation, radians; the squeeze
    /// turns a closing joint toward its upper end and never past it, and leaves the
    /// others (abduction) where the plan has them.
    Revolute {
        effort: f64,
        range: [f64; 2],
        closes: bool,
    },
}

/// One link of the rig, at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct RigLink {
    /// `None` for the root (the wrist or palm, which the arm drives kinematically).
    /// Parents come before their children.
    pub parent: Option<usize>,
    pub hinge: Hinge,
    /// Where the hinge is, at rest.
    pub anchor: [f64; 3],
    /// The motors' axes at rest, as columns (identity for the root).
    pub frame: [[f64; 3]; 3],
}

/// The hand's collision geometry and joints in its rest pose.
#[derive(Debug, Clone)]
pub struct HandRig {
    /// Convex pieces: (link, points); a link may have several or none.
    pieces: Vec<(usize, Vec<[f64; 3]>)>,
    /// Each piece's hull, made once from `pieces` (the same for every episode; `None`
    /// for a flat or degenerate piece, which collides with nothing).
    hulls: Vec<Option<rapier3d::prelude::SharedShape>>,
    /// Root first, parents before children.
    pub links: Vec<RigLink>,
}

const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

impl HandRig {
    /// A MANO-topology hand: one link per joint carrying the convex pieces of its
    /// vertices ([`crate::shapes::link_points`]; the palm has several), a ball joint at
    /// each finger joint's rest position whose motors act about its anatomical rest
    /// frame (flexion axis, abduction axis, bone).
    pub fn new(model: &mano::HandModel) -> Self {
        let joints = model.rest_joints();
        let mut links: Vec<RigLink> = (0..mano::NUM_JOINTS)
            .map(|j| RigLink {
                parent: mano::HandModel::parent(j),
                hinge: Hinge::Spherical,
                anchor: joints[j],
                frame: IDENTITY,
            })
            .collect();
        for (k, f) in model.rest_frames().iter().enumerate() {
            let cols = [f.flexion_axis, f.abduction_axis, f.bone];
            links[k + 1].frame = [0, 1, 2].map(|r| [0, 1, 2].map(|c| cols[c][r]));
        }
        Self::from_parts(crate::shapes::link_points(model, &model.v_template), links)
    }

    /// A rig from its convex pieces (link, rest-frame points) and links; each piece's
    /// hull is made here, once.
    fn from_parts(pieces: Vec<(usize, Vec<[f64; 3]>)>, links: Vec<RigLink>) -> Self {
        let hulls = pieces
            .iter()
            .map(|(_, pts)| {
                let pts: Vec<_> = pts.iter().map(|p| crate::v(*p)).collect();
                rapier3d::prelude::SharedShape::convex_hull(&pts).map(|h| crate::hull::fast(&h))
            })
            .collect();
        Self {
            pieces,
            hulls,
            links,
        }
    }

    /// The convex pieces: (link, rest-frame points); a link may have several or none.
    pub fn pieces(&self) -> &[(usize, Vec<[f64; 3]>)] {
        &self.pieces
    }

    /// The pieces' hulls, in the order of [`HandRig::pieces`] (`None`: degenerate).
    pub fn hulls(&self) -> &[Option<rapier3d::prelude::SharedShape>] {
        &self.hulls
    }

    pub fn num_links(&self) -> usize {
        self.links.len()
    }
}

type Rigid = ([[f64; 3]; 3], [f64; 3]);

fn compose(a: &Rigid, b: &Rigid) -> Rigid {
    let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| a.0[i][k] * b.0[k][j]).sum()));
    let t = [0, 1, 2].map(|i| (0..3).map(|k| a.0[i][k] * b.1[k]).sum::<f64>() + a.1[i]);
    (r, t)
}

fn inverse(a: &Rigid) -> Rigid {
    let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| a.0[j][i]));
    let t = [0, 1, 2].map(|i| -(0..3).map(|k| r[i][k] * a.1[k]).sum::<f64>());
    (r, t)
}

/// The angle of rotation `r` about the unit axis `a` (exact for a rotation about `a`).
fn angle_about(r: &[[f64; 3]; 3], a: [f64; 3]) -> f64 {
    let s = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    let c = r[0][0] + r[1][1] + r[2][2] - 1.0;
    (0.5 * vec3::dot(s, a)).atan2(0.5 * c)
}

/// The grasp closed further (what the hand closes to before lifting): every closing
/// joint turned `angle` radians more about its closing axis (a ball joint's flexion
/// axis; a revolute joint's axis, up to its upper limit), through its rest position,
/// and carried down the chain; the root stays where it is. This is the same for both
/// drives: the kinematic hand is posed there, the PD hand's motors aim there and stop
/// where the object resists.
pub fn squeeze(rig: &HandRig, target: &[LinkPose], angle: f64) -> HandFrame {
    let rigid = |l: &LinkPose| (l.rotation, l.translation);
    let mut out = target.to_vec();
    for (j, link) in rig.links.iter().enumerate() {
        let Some(p) = link.parent else {
            continue;
        };
        let local = compose(&inverse(&rigid(&target[p])), &rigid(&target[j]));
        let axis = link.frame.map(|r| r[0]);
        let turn = match link.hinge {
            Hinge::Spherical => angle,
            Hinge::Revolute {
                range,
                closes: true,
                ..
            } => {
                let now = angle_about(&local.0, axis);
                (now + angle).clamp(range[0], range[1].max(now)) - now
            }
            Hinge::Revolute { closes: false, .. } => 0.0,
        };
        let rot = mano::rotation_matrix(axis.map(|a| a * turn));
        let q = link.anchor;
        let about = (
            rot,
            [0, 1, 2].map(|i| q[i] - (0..3).map(|k| rot[i][k] * q[k]).sum::<f64>()),
        );
        let (rotation, translation) = compose(&compose(&rigid(&out[p]), &local), &about);
        out[j] = LinkPose {
            rotation,
            translation,
        };
    }
    out
}

/// A URDF robot hand as a rig, with the map from its poses to link poses.
///
/// Bodies: the root link and every link on a revolute joint (mimics included); a link
/// on a fixed joint, or without a joint, rides on its nearest such ancestor (its solids
/// join that body's pieces). Pieces: each collision solid's vertices (boxes, polyhedra,
/// closed meshes), one convex piece per solid. Rest: all joint angles zero, wrist at
/// the identity. Closing direction of a joint, from its limits alone
/// ([`robot_hand::Joint::closing_sign`]): where the middle of its range leans to one
/// side, that side closes (the flexion joints of LEAP and Allegro); a range centred on
/// zero (their abduction joints) or a continuous joint does not close. A hand whose
/// flexion ranges are centred on zero
/// would be squeezed nowhere: the lift test then holds with the planned grasp alone.
/// Joint limits are not rapier limits (a motor's target is set by turning its frame, so
/// the joint's own angle is always the error): the planned angles are within limits,
/// the squeeze stops at them, and the torque bound decides how far an object pushes a
/// link back.
#[derive(Debug, Clone)]
pub struct RobotRig {
    pub rig: HandRig,
    hand: RobotHand,
    /// Every collision solid at rest, with the rig link it rides on.
    solids: Vec<(usize, mesh::TriMesh)>,
    /// Per rig link, the robot link it is.
    source: Vec<usize>,
    /// Per robot link, the rig link it rides on.
    body_of: Vec<usize>,
    /// Per rig link, the inverse of its link's frame at rest.
    rest_inverse: Vec<Rigid>,
}

impl RobotRig {
    pub fn new(hand: &RobotHand) -> Result<Self, SimError> {
        let rest = hand.link_frames(&vec![0.0; hand.num_dofs()]);
        // The body each robot link rides on.
        let mut body_of = vec![0usize; hand.links.len()];
        let mut links: Vec<RigLink> = Vec::new();
        let mut source = Vec::new();
        for (i, l) in hand.links.iter().enumerate() {
            match (l.parent, l.joint) {
                (None, _) => {
                    if !links.is_empty() {
                        return Err(SimError::Input(format!(
                            "{}: link `{}` is a second root",
                            hand.path.display(),
                            l.name
                        )));
                    }
                    links.push(RigLink {
                        parent: None,
                        hinge: Hinge::Spherical,
                        anchor: rest[i].t,
                        frame: IDENTITY,
                    });
                    source.push(i);
                    body_of[i] = 0;
                }
                (Some(p), None) => body_of[i] = body_of[p],
                (Some(p), Some(j)) => {
                    let joint = &hand.joints[j];
                    let (lo, hi) = (joint.lower, joint.upper);
                    let sign = joint.closing_sign();
                    let s = if sign == 0.0 { 1.0 } else { sign };
                    let axis = vec3::scale(vec3::mat_vec(&rest[i].r, joint.axis), s);
                    let range = if s > 0.0 { [lo, hi] } else { [-hi, -lo] };
                    if !(joint.effort.is_finite() && joint.effort > 0.0) {
                        return Err(SimError::Input(format!(
                            "{}: joint `{}` has effort {} N·m: the PD drive needs a positive torque bound",
                            hand.path.display(),
                            joint.name,
                            joint.effort
                        )));
                    }
                    links.push(RigLink {
                        parent: Some(body_of[p]),
                        hinge: Hinge::Revolute {
                            effort: joint.effort,
                            range,
                            closes: sign != 0.0,
                        },
                        anchor: rest[i].t,
                        frame: completed_frame(axis),
                    });
                    body_of[i] = links.len() - 1;
                    source.push(i);
                }
            }
        }
        let mut solids = Vec::new();
        for (i, l) in hand.links.iter().enumerate() {
            for s in &l.solids {
                let mut m = s.mesh.clone();
                for v in &mut m.vertices {
                    *v = rest[i].apply(*v);
                }
                solids.push((body_of[i], m));
            }
        }
        let pieces = solids
            .iter()
            .map(|(k, m)| (*k, m.vertices.clone()))
            .collect();
        let rest_inverse = source
            .iter()
            .map(|&i| inverse(&(rest[i].r, rest[i].t)))
            .collect();
        Ok(Self {
            rig: HandRig::from_parts(pieces, links),
            hand: hand.clone(),
            solids,
            source,
            body_of,
            rest_inverse,
        })
    }

    pub fn hand(&self) -> &RobotHand {
        &self.hand
    }

    /// Every collision solid in its rest pose (closed meshes), with its rig link.
    pub fn solids(&self) -> &[(usize, mesh::TriMesh)] {
        &self.solids
    }

    /// All solids posed at `frame` (one link pose per rig link) as one mesh; the solids
    /// stay separate closed pieces.
    pub fn posed_mesh(&self, frame: &[LinkPose]) -> mesh::TriMesh {
        let mut out = mesh::TriMesh::new(Vec::new(), Vec::new());
        for (k, m) in &self.solids {
            let base = out.vertices.len() as u32;
            let l = &frame[*k];
            out.vertices.extend(m.vertices.iter().map(|&v| l.apply(v)));
            out.faces
                .extend(m.faces.iter().map(|f| f.map(|i| i + base)));
        }
        out
    }

    /// Every collision solid posed at `frame`, each its own closed mesh (in
    /// [`Self::solids`]' order): what volume metrics take, since solids of neighbouring
    /// links may overlap.
    pub fn posed_solids(&self, frame: &[LinkPose]) -> Vec<mesh::TriMesh> {
        self.solids
            .iter()
            .map(|(k, m)| {
                let l = &frame[*k];
                let v = m.vertices.iter().map(|&v| l.apply(v)).collect();
                mesh::TriMesh::new(v, m.faces.clone())
            })
            .collect()
    }

    /// Each rig link's joint position at `frame` (the root's origin first): a robot
    /// hand's keypoints, as MANO's joints are a human hand's.
    pub fn keypoints(&self, frame: &[LinkPose]) -> Vec<[f64; 3]> {
        self.rig
            .links
            .iter()
            .zip(frame)
            .map(|(link, l)| l.apply(link.anchor))
            .collect()
    }

    /// Each convex piece's points posed at `frame`: the hand as
    /// [`crate::simulation_displacement`] takes it.
    pub fn posed_pieces(&self, frame: &[LinkPose]) -> Vec<Vec<[f64; 3]>> {
        self.rig
            .pieces
            .iter()
            .map(|(k, pts)| {
                let l = &frame[*k];
                pts.iter().map(|&v| l.apply(v)).collect()
            })
            .collect()
    }

    /// The rig link robot link `link` ([`RobotHand::links`] index) rides on.
    pub fn rig_link(&self, link: usize) -> Option<usize> {
        self.body_of.get(link).copied()
    }

    /// The robot link (an index into [`RobotHand::links`]) that rig link `link` is.
    pub fn source_link(&self, link: usize) -> Option<usize> {
        self.source.get(link).copied()
    }

    /// The link poses of a robot pose (`6 + dof` values: wrist translation, wrist
    /// axis-angle, joint angles — [`robot_hand::RobotLayer`]'s layout): each body's
    /// world frame times the inverse of its rest frame.
    pub fn frame(&self, pose: &[f64]) -> Result<HandFrame, SimError> {
        if pose.len() != self.hand.pose_dim() {
            return Err(SimError::Input(format!(
                "{}: a pose has {} values (wrist 6 + {} joint angles), got {}",
                self.hand.path.display(),
                self.hand.pose_dim(),
                self.hand.num_dofs(),
                pose.len()
            )));
        }
        if let Some(k) = pose.iter().position(|x| !x.is_finite()) {
            return Err(SimError::Input(format!(
                "{}: pose value {k} is {}",
                self.hand.path.display(),
                pose[k]
            )));
        }
        let wrist = Transform {
            r: mano::rotation_matrix([pose[3], pose[4], pose[5]]),
            t: [pose[0], pose[1], pose[2]],
        };
        let frames = self.hand.link_frames(&pose[6..]);
        Ok(self
            .source
            .iter()
            .zip(&self.rest_inverse)
            .map(|(&i, inv)| {
                let w = wrist.then(&frames[i]);
                let (rotation, translation) = compose(&(w.r, w.t), inv);
                LinkPose {
                    rotation,
                    translation,
                }
            })
            .collect())
    }
}

/// A right-handed orthonormal frame whose first column is the unit `axis`.
fn completed_frame(axis: [f64; 3]) -> [[f64; 3]; 3] {
    let a = vec3::normalize(axis);
    let helper = if a[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let b = vec3::normalize(vec3::cross(a, helper));
    let c = vec3::cross(a, b);
    [0, 1, 2].map(|r| [a[r], b[r], c[r]])
}
