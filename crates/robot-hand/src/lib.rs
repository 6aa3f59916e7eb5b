//! URDF robot hands: a kinematic tree of rigid links on revolute joints, the same kind
//! of differentiable hand the planner uses for MANO, read from a URDF file.
//!
//! **Loading** ([`RobotHand::load`]): the URDF is parsed by `urdf-rs`; meshes are resolved
//! relative to the file's folder. Revolute and continuous joints are the hand's degrees
//! of freedom, in the file's order; fixed joints are folded into their child's frame;
//! mimic joints follow the joint they name (`q = multiplier · q_other + offset`).
//! Prismatic, floating and planar joints are refused, naming the joint.
//!
//! **Geometry**: each link's *collision* elements, as closed solids in the link's frame:
//! boxes exactly (12 triangles), spheres and cylinders as fine polyhedra, meshes read and
//! checked to be closed, consistently oriented solids. A mesh that is not (an open CAD
//! shell) is an error naming the link and the file. Visual meshes, which in the bundled
//! LEAP and Allegro files are mostly open shells, are not read: penetration, volumes,
//! contact and physics all need solids.
//!
//! **Forward kinematics** ([`RobotLayer::forward`]): a pose is the wrist's translation and
//! axis-angle orientation (as MANO's `transl` and `global_orient`) followed by the joint
//! angles, `[B, 6 + dof]`; out come every link's world rotation and translation and
//! every solid's vertices, on tch, so gradients flow to the pose.

mod anatomy;
mod kinematics;
mod planning;

use std::path::{Path, PathBuf};

pub use anatomy::{CLOSING_LEAN, Finger, Palm};
pub use kinematics::{Forward, RobotLayer};
use mesh::{TriMesh, vec3};
pub use planning::{PLANNING_SPACING, PlanningHand};

/// Everything that can go wrong reading a hand; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum RobotHandError {
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("{path}: link `{link}`: {message}")]
    Link {
        path: PathBuf,
        link: String,
        message: String,
    },
    #[error("{path}: joint `{joint}`: {message}")]
    Joint {
        path: PathBuf,
        joint: String,
        message: String,
    },
    #[error(transparent)]
    Torch(#[from] tch::TchError),
    #[error("{0}")]
    Input(String),
}

/// A rigid transform: `x ↦ r · x + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    pub r: [[f64; 3]; 3],
    pub t: [f64; 3],
}

impl Transform {
    pub const IDENTITY: Self = Self {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        t: [0.0; 3],
    };

    /// URDF's `<origin xyz rpy>`: `R = Rz(yaw) · Ry(pitch) · Rx(roll)`, then the offset.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        let (sr, cr) = rpy[0].sin_cos();
        let (sp, cp) = rpy[1].sin_cos();
        let (sy, cy) = rpy[2].sin_cos();
        Self {
            r: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            t: xyz,
        }
    }

    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        vec3::add(vec3::mat_vec(&self.r, x), self.t)
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn then(&self, other: &Self) -> Self {
        Self {
            r: vec3::mat_mul(&self.r, &other.r),
            t: self.apply(other.t),
        }
    }
}

/// What a link's solid was made from.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Box { size: [f64; 3] },
    Sphere { radius: f64 },
    Cylinder { radius: f64, length: f64 },
    Mesh { file: PathBuf },
}

/// One closed solid of a link, in the link's frame.
#[derive(Debug, Clone)]
pub struct Solid {
    pub shape: Shape,
    pub mesh: TriMesh,
}

/// A link: its place in the tree and its solids.
#[derive(Debug, Clone)]
pub struct Link {
    pub name: String,
    /// The parent link (`None` for the root).
    pub parent: Option<usize>,
    /// The link's frame in its parent's at zero joint angles (fixed joints folded in).
    pub origin: Transform,
    /// The revolute joint between the parent and this link, if any (an index into
    /// [`RobotHand::joints`]).
    pub joint: Option<usize>,
    pub solids: Vec<Solid>,
}

/// A revolute (or continuous) joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    /// The link it moves.
    pub child: usize,
    /// Unit axis in the child's frame.
    pub axis: [f64; 3],
    /// Radians; ±∞ for a continuous joint.
    pub lower: f64,
    pub upper: f64,
    /// N·m (URDF's `effort`).
    pub effort: f64,
    /// rad/s.
    pub velocity: f64,
    /// `Some((joint, multiplier, offset))`: follows that joint instead of being a degree
    /// of freedom.
    pub mimic: Option<(usize, f64, f64)>,
}

/// A robot hand read from a URDF file.
#[derive(Debug, Clone)]
pub struct RobotHand {
    pub name: String,
    pub path: PathBuf,
    /// Parents before children; the root first.
    pub links: Vec<Link>,
    /// Every revolute joint, in the file's order.
    pub joints: Vec<Joint>,
    /// The joints that are degrees of freedom (not mimics), in the file's order: the
    /// pose vector's angles.
    pub dofs: Vec<usize>,
}

/// Segments of a cylinder's and levels of a sphere's polyhedron.
const CYLINDER_SIDES: usize = 32;
const SPHERE_LEVELS: u32 = 3;

impl RobotHand {
    /// Reads a URDF hand and its collision meshes; see the crate's documentation.
    pub fn load(path: &Path) -> Result<Self, RobotHandError> {
        let file_err = |message: String| RobotHandError::File {
            path: path.to_owned(),
            message,
        };
        if !path.is_file() {
            return Err(file_err("no such file".into()));
        }
        let robot = urdf_rs::read_file(path).map_err(|e| file_err(format!("not a URDF: {e}")))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        if robot.links.is_empty() {
            return Err(file_err("no links".into()));
        }
        let index = |name: &str| robot.links.iter().position(|l| l.name == name);
        let joint_err = |joint: &str, message: String| RobotHandError::Joint {
            path: path.to_owned(),
            joint: joint.to_owned(),
            message,
        };
        // The tree: each joint's (parent, child) link, and each link's parent joint.
        let mut ends: Vec<(usize, usize)> = Vec::with_capacity(robot.joints.len());
        let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
        for (ji, j) in robot.joints.iter().enumerate() {
            let (Some(p), Some(c)) = (index(&j.parent.link), index(&j.child.link)) else {
                return Err(joint_err(
                    &j.name,
                    format!(
                        "connects `{}` to `{}`, and the file has no link of one of those names",
                        j.parent.link, j.child.link
                    ),
                ));
            };
            if let Some(other) = parent_joint[c] {
                return Err(joint_err(
                    &j.name,
                    format!(
                        "link `{}` already has parent joint `{}` (a link has one parent)",
                        j.child.link, robot.joints[other].name
                    ),
                ));
            }
            parent_joint[c] = Some(ji);
            ends.push((p, c));
        }
        let roots: Vec<usize> = (0..robot.links.len())
            .filter(|&l| parent_joint[l].is_none())
            .collect();
        if roots.len() != 1 {
            let names: Vec<&str> = roots
                .iter()
                .map(|&l| robot.links[l].name.as_str())
                .collect();
            return Err(file_err(format!(
                "expected one root link, found {} ({})",
                roots.len(),
                names.join(", ")
            )));
        }
        // Parents before children (breadth first from the root); a link not reached is
        // on a cycle.
        let mut order = vec![roots[0]];
        let mut k = 0;
        while k < order.len() {
            let l = order[k];
            order.extend(ends.iter().filter(|e| e.0 == l).map(|e| e.1));
            k += 1;
        }
        if order.len() != robot.links.len() {
            return Err(file_err(
                "the joints do not form a tree (a cycle of links)".into(),
            ));
        }
        // The file's link index → its place in `order`.
        let mut placed = vec![0; order.len()];
        for (k, &l) in order.iter().enumerate() {
            placed[l] = k;
        }

        let mut joints = Vec::new();
        let mut joint_of_urdf: Vec<Option<usize>> = vec![None; robot.joints.len()];
        for (ji, j) in robot.joints.iter().enumerate() {
            use urdf_rs::JointType as T;
            let child = placed[ends[ji].1];
            let (lower, upper) = match j.joint_type {
                T::Fixed => continue,
                T::Revolute => (j.limit.lower, j.limit.upper),
                T::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
                ref other => {
                    return Err(joint_err(
                        &j.name,
                        format!(
                            "type {other:?} is not supported (revolute, continuous and fixed are)"
                        ),
                    ));
                }
            };
            if j.joint_type == T::Revolute
                && !(lower.is_finite() && upper.is_finite() && lower <= upper)
            {
                return Err(joint_err(
                    &j.name,
                    format!("limits [{lower}, {upper}] are not a finite range"),
                ));
            }
            let a = j.axis.xyz.0;
            let n = vec3::norm(a);
            if !(n.is_finite() && n > 1e-9) {
                return Err(joint_err(&j.name, format!("axis {a:?} has no direction")));
            }
            let (effort, velocity) = (j.limit.effort, j.limit.velocity);
            if !(effort.is_finite() && effort >= 0.0) {
                return Err(joint_err(
                    &j.name,
                    format!("effort {effort} is not a torque"),
                ));
            }
            joint_of_urdf[ji] = Some(joints.len());
            joints.push(Joint {
                name: j.name.clone(),
                child,
                axis: a.map(|x| x / n),
                lower,
                upper,
                effort,
                velocity,
                mimic: None,
            });
        }
        for (ji, j) in robot.joints.iter().enumerate() {
            let (Some(me), Some(m)) = (joint_of_urdf[ji], &j.mimic) else {
                continue;
            };
            let followed = robot.joints.iter().position(|o| o.name == m.joint);
            let Some((urdf_other, other)) = followed.and_then(|o| joint_of_urdf[o].map(|k| (o, k)))
            else {
                return Err(joint_err(
                    &j.name,
                    format!(
                        "mimics `{}`, which is not a revolute joint of the file",
                        m.joint
                    ),
                ));
            };
            if robot.joints[urdf_other].mimic.is_some() {
                return Err(joint_err(
                    &j.name,
                    format!(
                        "mimics `{}`, itself a mimic (chains are not supported)",
                        m.joint
                    ),
                ));
            }
            joints[me].mimic = Some((other, m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0)));
        }
        let dofs: Vec<usize> = (0..joints.len())
            .filter(|&j| joints[j].mimic.is_none())
            .collect();

        let mut links = Vec::with_capacity(order.len());
        for &l in &order {
            let ul = &robot.links[l];
            let (parent, origin, joint) = match parent_joint[l] {
                None => (None, Transform::IDENTITY, None),
                Some(ji) => {
                    let j = &robot.joints[ji];
                    (
                        Some(placed[ends[ji].0]),
                        Transform::from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0),
                        joint_of_urdf[ji],
                    )
                }
            };
            let solids = ul
                .collision
                .iter()
                .map(|c| solid(path, dir, &ul.name, c))
                .collect::<Result<Vec<_>, _>>()?;
            links.push(Link {
                name: ul.name.clone(),
                parent,
                origin,
                joint,
                solids,
            });
        }
        if links.iter().all(|l| l.solids.is_empty()) {
            return Err(file_err("no link has collision geometry".into()));
        }
        Ok(Self {
            name: robot.name.clone(),
            path: path.to_owned(),
            links,
            joints,
            dofs,
        })
    }

    /// Degrees of freedom: the joint angles of a pose.
    pub fn num_dofs(&self) -> usize {
        self.dofs.len()
    }

    /// Values of a pose: wrist translation 3, wrist axis-angle 3, joint angles.
    pub fn pose_dim(&self) -> usize {
        6 + self.num_dofs()
    }

    /// Every joint's angle (mimics included) from the degrees of freedom `q`.
    pub fn joint_angles(&self, q: &[f64]) -> Vec<f64> {
        let mut all = vec![0.0; self.joints.len()];
        for (k, &j) in self.dofs.iter().enumerate() {
            all[j] = q[k];
        }
        for (j, joint) in self.joints.iter().enumerate() {
            if let Some((o, m, off)) = joint.mimic {
                all[j] = m * all[o] + off;
            }
        }
        all
    }

    /// Every link's frame in the root's at joint angles `q` (degrees of freedom), in f64:
    /// the reference the tch forward pass is tested against, and for one-off queries.
    pub fn link_frames(&self, q: &[f64]) -> Vec<Transform> {
        let angles = self.joint_angles(q);
        let mut frames: Vec<Transform> = Vec::with_capacity(self.links.len());
        for l in &self.links {
            let mut local = l.origin;
            if let Some(j) = l.joint {
                let rot = Transform {
                    r: mano::rotation_matrix(self.joints[j].axis.map(|a| a * angles[j])),
                    t: [0.0; 3],
                };
                local = local.then(&rot);
            }
            let f = match l.parent {
                Some(p) => frames[p].then(&local),
                None => local,
            };
            frames.push(f);
        }
        frames
    }

    /// All solids' vertices at joint angles `q`, root frame, in link order.
    pub fn vertices_at(&self, q: &[f64]) -> Vec<[f64; 3]> {
        let frames = self.link_frames(q);
        self.links
            .iter()
            .zip(&frames)
            .flat_map(|(l, f)| {
                l.solids
                    .iter()
                    .flat_map(move |s| s.mesh.vertices.iter().map(move |&v| f.apply(v)))
            })
            .collect()
    }

    /// All solids as one mesh at joint angles `q` (root frame); the solids stay separate
    /// closed pieces.
    pub fn mesh_at(&self, q: &[f64]) -> TriMesh {
        let vertices = self.vertices_at(q);
        let mut faces = Vec::new();
        let mut base = 0u32;
        for s in self.links.iter().flat_map(|l| &l.solids) {
            faces.extend(s.mesh.faces.iter().map(|f| f.map(|i| i + base)));
            base += s.mesh.vertices.len() as u32;
        }
        TriMesh::new(vertices, faces)
    }

    /// The joint angles halfway between each degree of freedom's limits (0 for a
    /// continuous joint).
    pub fn mid_pose(&self) -> Vec<f64> {
        self.dofs
            .iter()
            .map(|&j| {
                let (lo, hi) = (self.joints[j].lower, self.joints[j].upper);
                if lo.is_finite() && hi.is_finite() {
                    0.5 * (lo + hi)
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// A summary for `tpgp hand info`: joints with limits, links with their solids, the
    /// size at zero joint angles.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "{} ({}): {} links, {} revolute joints ({} degrees of freedom; a pose has {} values: wrist translation 3, axis-angle 3, joint angles)\n",
            self.name,
            self.path.display(),
            self.links.len(),
            self.joints.len(),
            self.num_dofs(),
            self.pose_dim()
        );
        s += "joints (angles in degrees):\n";
        for j in &self.joints {
            let child = &self.links[j.child];
            let parent = child.parent.map_or("-", |p| self.links[p].name.as_str());
            s += &format!(
                "  {:<16} {} → {}  axis [{:.3}, {:.3}, {:.3}]  limits [{:.1}, {:.1}]  effort {} N·m{}\n",
                j.name,
                parent,
                child.name,
                j.axis[0],
                j.axis[1],
                j.axis[2],
                j.lower.to_degrees(),
                j.upper.to_degrees(),
                j.effort,
                j.mimic.map_or(String::new(), |(o, m, off)| format!(
                    "  mimics {} × {m} + {off}",
                    self.joints[o].name
                ))
            );
        }
        s += "links (collision solids, link frame):\n";
        for l in &self.links {
            if l.solids.is_empty() {
                s += &format!("  {:<20} no collision geometry\n", l.name);
                continue;
            }
            let mut kinds: Vec<String> = Vec::new();
            let mut count = |one: &str, many: &str, n: usize| {
                if n > 0 {
                    kinds.push(format!("{n} {}", if n > 1 { many } else { one }));
                }
            };
            let of = |f: fn(&Shape) -> bool| l.solids.iter().filter(|x| f(&x.shape)).count();
            count("box", "boxes", of(|x| matches!(x, Shape::Box { .. })));
            count(
                "sphere",
                "spheres",
                of(|x| matches!(x, Shape::Sphere { .. })),
            );
            count(
                "cylinder",
                "cylinders",
                of(|x| matches!(x, Shape::Cylinder { .. })),
            );
            count("mesh", "meshes", of(|x| matches!(x, Shape::Mesh { .. })));
            let files: Vec<String> = l
                .solids
                .iter()
                .filter_map(|x| match &x.shape {
                    Shape::Mesh { file } => {
                        file.file_name().map(|n| n.to_string_lossy().into_owned())
                    }
                    _ => None,
                })
                .collect();
            let verts: usize = l.solids.iter().map(|x| x.mesh.vertices.len()).sum();
            let vol: f64 = l.solids.iter().map(|x| x.mesh.signed_volume()).sum();
            s += &format!(
                "  {:<20} {}{}; {verts} vertices; {:.2} cm³\n",
                l.name,
                kinds.join(" + "),
                if files.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", files.join(", "))
                },
                vol * 1e6
            );
        }
        let m = self.mesh_at(&vec![0.0; self.num_dofs()]);
        if let Some((lo, hi)) = m.bounds() {
            s += &format!(
                "size at zero angles: {:.1} × {:.1} × {:.1} cm (x × y × z, root frame); {} vertices, {} faces; solids' volumes sum to {:.1} cm³ (overlaps counted twice)\n",
                (hi[0] - lo[0]) * 100.0,
                (hi[1] - lo[1]) * 100.0,
                (hi[2] - lo[2]) * 100.0,
                m.vertices.len(),
                m.faces.len(),
                self.links
                    .iter()
                    .flat_map(|l| &l.solids)
                    .map(|s| s.mesh.signed_volume())
                    .sum::<f64>()
                    * 1e6
            );
        }
        s
    }
}

/// One `<collision>` element as a closed solid in the link's frame.
fn solid(
    path: &Path,
    dir: &Path,
    link: &str,
    c: &urdf_rs::Collision,
) -> Result<Solid, RobotHandError> {
    let err = |message: String| RobotHandError::Link {
        path: path.to_owned(),
        link: link.to_owned(),
        message,
    };
    let positive = |what: &str, v: f64| {
        if v.is_finite() && v > 0.0 && v < 10.0 {
            Ok(v)
        } else {
            Err(err(format!("{what} {v} is not a length in metres")))
        }
    };
    let (shape, local) = match &c.geometry {
        urdf_rs::Geometry::Box { size } => {
            let s = size.0;
            for v in s {
                positive("box size", v)?;
            }
            let h = s.map(|x| x / 2.0);
            (
                Shape::Box { size: s },
                mesh::primitives::cuboid(h.map(|x| -x), h),
            )
        }
        urdf_rs::Geometry::Sphere { radius } => {
            let r = positive("sphere radius", *radius)?;
            (
                Shape::Sphere { radius: r },
                mesh::primitives::icosphere([0.0; 3], r, SPHERE_LEVELS),
            )
        }
        urdf_rs::Geometry::Cylinder { radius, length } => {
            let (r, h) = (
                positive("cylinder radius", *radius)?,
                positive("cylinder length", *length)?,
            );
            // URDF's cylinder is centred on its origin along z.
            let mut m = mesh::primitives::cylinder(r, h, CYLINDER_SIDES);
            for v in &mut m.vertices {
                v[2] -= h / 2.0;
            }
            (
                Shape::Cylinder {
                    radius: r,
                    length: h,
                },
                m,
            )
        }
        urdf_rs::Geometry::Capsule { .. } => {
            return Err(err("capsule collision geometry is not supported".into()));
        }
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let rel = filename.strip_prefix("file://").unwrap_or(filename);
            if rel.starts_with("package://") {
                return Err(err(format!(
                    "mesh `{filename}`: package:// paths need a ROS workspace; give the path relative to the URDF"
                )));
            }
            let file = dir.join(rel);
            let mut m = mesh::read::read(&file).map_err(|e| err(e.to_string()))?;
            let k = scale.as_ref().map_or([1.0; 3], |s| s.0);
            for v in &mut m.vertices {
                for a in 0..3 {
                    v[a] *= k[a];
                }
            }
            if k.iter().product::<f64>() < 0.0 {
                m.flip_orientation();
            }
            let opts = mesh::validate::Options {
                min_extent: 1e-3,
                max_extent: 1.0,
                ..Default::default()
            };
            let report = mesh::validate::check(&m, &opts);
            if !report.is_valid() {
                return Err(err(format!(
                    "{}: not a closed solid ({}); penetration, volumes and physics need one",
                    file.display(),
                    report.error_summary()
                )));
            }
            (Shape::Mesh { file }, report.mesh)
        }
    };
    let o = Transform::from_xyz_rpy(c.origin.xyz.0, c.origin.rpy.0);
    let vertices = local.vertices.iter().map(|&v| o.apply(v)).collect();
    Ok(Solid {
        shape,
        mesh: TriMesh::new(vertices, local.faces),
    })
}
