//! The lift test behind GSR: the object rests on a table; the hand follows the planned
//! trajectory, closes a little past its target, lifts, and holds.
//!
//! The hand is a [`HandRig`]: one rigid body per link, each carrying convex pieces (a
//! MANO-topology hand: one body per joint, the hulls of its link's vertices, the palm as
//! several pieces; a URDF robot hand: the root and every jointed link, one piece per
//! collision solid). With the PD drive ([`HandDrive::Pd`], the default) the root is a
//! kinematic body that follows the trajectory (a position-controlled arm) and every
//! other link is a dynamic body hung from its parent at its joint's rest position — by
//! a spherical joint with three angular motors (MANO) or a revolute joint about its
//! URDF axis with one (a robot hand, its torque bound the URDF's effort); force-based
//! PD motors with a torque bound pull each link toward the planned local rotation.
//! Fingers therefore yield to the object: a finger that would pass through
//! it stops on its surface and presses with bounded torque, and the grip comes from the
//! squeeze past the target ([`squeeze`]: every closing joint turned `squeeze_deg` further).
//! Targets are set by rotating the parent-side joint frame to the planned local rotation
//! each step, so the motors always aim at zero error (rapier measures per-axis angles as
//! 2·asin of quaternion components, exact only near zero). The hand has no gravity (the
//! arm carries it) and does not collide with itself. Two numerical choices make the grip
//! reach the object, both measured: an armature inertia per finger link (without it the
//! motors act as velocity servos on few-gram links) and a mass at each finger joint
//! (without it rapier's iterative solver, at its default 4 iterations, lets a 1 kg object
//! sink through the chain of gram-scale links: the synthesiser's grasps then drop).
//! [`HandDrive::Kinematic`] keeps the earlier protocol: every link follows the trajectory
//! exactly. Between trajectory frames link poses are interpolated (slerp for rotations)
//! at the physics rate.

use rapier3d::glamx::Quat;
use rapier3d::prelude::*;
use serde::Serialize;

use crate::rig::{HandFrame, HandRig, Hinge, LinkPose, squeeze};
use crate::{ObjectShape, SimError};
use tpgp_config::{HandDrive, SimConfig};

/// Why an episode ended as it did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Outcome {
    Success,
    /// Before the hand closed, the approach moved the object: its bounding box's corners
    /// by more than `sim.knock_over_shift` (3 cm) on average.
    KnockedOver,
    /// After closing, no hand link touches the object.
    NeverContacted,
    /// The object did not come up with the hand.
    DroppedDuringLift,
    /// It came up, then fell or slid during the hold.
    SlippedDuringHold,
}

/// The corner shift (metres) that counts as the object having moved, for
/// [`LiftResult::moved_at`]: a third of the default knock-over threshold, well above the
/// settling jitter (below 1 mm).
pub const MOVED_SHIFT: f64 = 0.01;

/// A snapshot of the simulated scene, for inspection and export.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimState {
    /// Simulated time, seconds.
    pub time: f64,
    /// The object's rigid motion from its mesh coordinates (`x = R·x_mesh + t`).
    pub object: LinkPose,
    /// Each simulated hand link: (joint, pose).
    pub links: Vec<(usize, LinkPose)>,
}

/// One lift episode's record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiftResult {
    pub outcome: Outcome,
    pub success: bool,
    /// Object height gain over its rest pose at the end, cm.
    pub height_gain_cm: f64,
    /// Horizontal displacement of the object during the approach, cm.
    pub approach_push_cm: f64,
    /// Tilt of the object during the approach, degrees.
    pub approach_tilt_deg: f64,
    /// Mean displacement of the object's bounding-box corners during the approach, cm
    /// (what decides [`Outcome::KnockedOver`]).
    pub approach_shift_cm: f64,
    /// When and where the hand first touched the object during the approach: the
    /// fraction of the approach's duration (0 at its first frame, 1 at the target) and
    /// the joint whose link touched (0 the palm); `None` if it did not before closing.
    pub first_touch: Option<(f64, usize)>,
    /// The fraction of the approach's duration at which the object's bounding-box
    /// corners had first moved more than [`MOVED_SHIFT`] on average (`None`: never).
    /// With `first_touch`, this tells a knock-over on the way from one at arrival.
    pub moved_at: Option<f64>,
    pub steps: usize,
    /// Snapshots at the trajectory's frame rate, when asked for.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub states: Vec<SimState>,
}

fn quat(r: &[[f64; 3]; 3]) -> Quat {
    let m = rapier3d::glamx::Mat3::from_cols(
        Vector::new(r[0][0] as f32, r[1][0] as f32, r[2][0] as f32),
        Vector::new(r[0][1] as f32, r[1][1] as f32, r[2][1] as f32),
        Vector::new(r[0][2] as f32, r[1][2] as f32, r[2][2] as f32),
    );
    Quat::from_mat3(&m).normalize()
}

fn vec3(p: [f64; 3]) -> Vector {
    Vector::new(p[0] as f32, p[1] as f32, p[2] as f32)
}

fn pose_of(l: &LinkPose) -> Pose {
    Pose::from_parts(vec3(l.translation), quat(&l.rotation))
}

fn lerp_pose(a: &Pose, b: &Pose, t: f32) -> Pose {
    Pose::from_parts(
        a.translation.lerp(b.translation, t),
        a.rotation.slerp(b.rotation, t),
    )
}

fn lifted(p: &Pose, dz: f32) -> Pose {
    Pose::from_parts(p.translation + Vector::new(0.0, 0.0, dz), p.rotation)
}

fn link_pose_of(p: &Pose) -> LinkPose {
    let m = rapier3d::glamx::Mat3::from_quat(p.rotation);
    let c = [m.x_axis, m.y_axis, m.z_axis];
    LinkPose {
        rotation: [0, 1, 2].map(|r| [0, 1, 2].map(|col| f64::from(c[col][r]))),
        translation: [p.translation.x, p.translation.y, p.translation.z].map(f64::from),
    }
}

struct Episode {
    w: PhysicsWorld,
    /// Record a [`SimState`] every this many steps (0: never).
    record_every: usize,
    states: Vec<SimState>,
    object: RigidBodyHandle,
    object_collider: ColliderHandle,
    table: ColliderHandle,
    /// One body per joint, indexed by joint.
    bodies: Vec<RigidBodyHandle>,
    /// The links that collide: (joint, collider).
    colliders: Vec<(usize, ColliderHandle)>,
    /// The PD hand's motorised joints: (child joint, parent joint, handle, anchor,
    /// anatomical frame).
    motors: Vec<(usize, usize, ImpulseJointHandle, Vector, Quat)>,
    steps: usize,
}

impl Episode {
    /// Sets every link's target for the next step: kinematic links move there, PD links'
    /// motors aim at the parent-relative rotation, then steps the world.
    fn drive(&mut self, poses: &[Pose]) {
        let kinematic_links = if self.motors.is_empty() {
            self.bodies.len()
        } else {
            1
        };
        for (j, b) in self.bodies.iter().enumerate().take(kinematic_links) {
            self.w.bodies[*b].set_next_kinematic_position(poses[j]);
        }
        for (child, parent, h, anchor, frame) in &self.motors {
            let local = poses[*parent].rotation.inverse() * poses[*child].rotation;
            if let Some(joint) = self.w.impulse_joints.get_mut(*h, false) {
                joint
                    .data
                    .set_local_frame1(Pose::from_parts(*anchor, (local * *frame).normalize()));
            }
        }
        self.w.step();
        self.steps += 1;
        if self.record_every > 0 && self.steps.is_multiple_of(self.record_every) {
            let state = SimState {
                time: self.steps as f64 * f64::from(self.w.integration_parameters.dt),
                object: link_pose_of(self.w.bodies[self.object].position()),
                links: self
                    .bodies
                    .iter()
                    .enumerate()
                    .map(|(j, b)| (j, link_pose_of(self.w.bodies[*b].position())))
                    .collect(),
            };
            self.states.push(state);
        }
    }

    fn touching(&self, a: ColliderHandle, b: ColliderHandle) -> bool {
        self.w
            .narrow_phase
            .contact_pair(a, b)
            .is_some_and(|p| p.has_any_active_contact())
    }

    /// The first link (lowest joint) in contact with the object, if any.
    fn touching_link(&self) -> Option<usize> {
        self.colliders
            .iter()
            .filter(|(_, c)| self.touching(*c, self.object_collider))
            .map(|(j, _)| *j)
            .min()
    }

    fn hand_contact(&self) -> bool {
        self.colliders
            .iter()
            .any(|(_, c)| self.touching(*c, self.object_collider))
    }

    fn com(&self) -> Vector {
        self.w.bodies[self.object].center_of_mass()
    }

    fn up(&self) -> Vector {
        self.w.bodies[self.object].rotation() * Vector::Z
    }
}

/// Runs one lift episode. `approach` holds the trajectory's frames (the last is the
/// target grasp) at `fps`; before lifting the hand closes to [`squeeze`] of the target by
/// `cfg.squeeze_deg`. Object geometry is in world coordinates, resting on the table top
/// z = 0. With `record`, the result carries a [`SimState`] per frame. Episodes share
/// nothing: run many in parallel (rayon) for a benchmark.
pub fn lift_test(
    rig: &HandRig,
    approach: &[HandFrame],
    object: &ObjectShape,
    fps: f64,
    cfg: &SimConfig,
    record: bool,
) -> Result<LiftResult, SimError> {
    if approach.is_empty() {
        return Err(SimError::Input("the trajectory has no frames".into()));
    }
    if !(fps.is_finite() && fps > 0.0) {
        return Err(SimError::Input(format!(
            "frame rate {fps} must be positive"
        )));
    }
    if let Some(k) = approach.iter().position(|f| f.len() != rig.num_links()) {
        return Err(SimError::Input(format!(
            "trajectory frame {k} has {} link poses; the hand has {} links",
            approach[k].len(),
            rig.num_links()
        )));
    }
    let bad = approach.iter().flatten().any(|l| {
        l.translation
            .iter()
            .chain(l.rotation.iter().flatten())
            .any(|x| !x.is_finite())
    });
    if bad {
        return Err(SimError::Input("a link pose is NaN or infinite".into()));
    }
    let mut w = crate::new_world(cfg);
    let table_body =
        w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.05)));
    let table = w.insert_collider(
        ColliderBuilder::cuboid(1.0, 1.0, 0.05)
            .friction(cfg.table_friction as f32)
            .collision_groups(InteractionGroups::new(
                TABLE_GROUP,
                Group::ALL ^ HAND_GROUP,
                InteractionTestMode::And,
            )),
        Some(table_body),
    );
    let (obj, object_collider) = crate::insert_object(&mut w, object, lift_mass(object, cfg), cfg);
    let first: Vec<Pose> = approach[0].iter().map(pose_of).collect();
    let (bodies, colliders, motors) = insert_hand(&mut w, rig, &first, cfg);
    let steps_of = |s: f64| ((s / cfg.dt).round() as usize).max(1);
    let per_frame = steps_of(1.0 / fps);
    let mut ep = Episode {
        w,
        record_every: if record { per_frame } else { 0 },
        states: Vec::new(),
        object: obj,
        object_collider,
        table,
        bodies,
        colliders,
        motors,
        steps: 0,
    };

    // Settle the object on the table with the hand at its start pose.
    for _ in 0..steps_of(cfg.settle_s) {
        ep.drive(&first);
    }
    let rest = ep.com();
    let rest_up = ep.up();
    let rest_pose = *ep.w.bodies[ep.object].position();

    // Approach: follow the trajectory at `fps`.
    let frames: Vec<Vec<Pose>> = approach
        .iter()
        .map(|f| f.iter().map(pose_of).collect())
        .collect();
    let total = (frames.len().saturating_sub(1) * per_frame).max(1) as f64;
    let (mut first_touch, mut moved_at) = (None, None);
    for (f, pair) in frames.windows(2).enumerate() {
        for s in 1..=per_frame {
            let t = s as f32 / per_frame as f32;
            let p: Vec<Pose> = pair[0]
                .iter()
                .zip(&pair[1])
                .map(|(a, b)| lerp_pose(a, b, t))
                .collect();
            ep.drive(&p);
            let at = (f * per_frame + s) as f64 / total;
            if first_touch.is_none() {
                first_touch = ep.touching_link().map(|j| (at, j));
            }
            if moved_at.is_none()
                && crate::mean_shift(
                    &object.corners,
                    &rest_pose,
                    ep.w.bodies[ep.object].position(),
                ) > MOVED_SHIFT
            {
                moved_at = Some(at);
            }
        }
    }
    let after = ep.com();
    let push = ((after.x - rest.x).powi(2) + (after.y - rest.y).powi(2)).sqrt();
    let tilt = rest_up.dot(ep.up()).clamp(-1.0, 1.0).acos().to_degrees();
    let shift = crate::mean_shift(
        &object.corners,
        &rest_pose,
        ep.w.bodies[ep.object].position(),
    );
    let finish = |ep: Episode, outcome: Outcome| {
        let gain = f64::from(ep.com().z - rest.z) * 100.0;
        Ok(LiftResult {
            outcome,
            success: outcome == Outcome::Success,
            height_gain_cm: gain,
            approach_push_cm: f64::from(push) * 100.0,
            approach_tilt_deg: f64::from(tilt),
            approach_shift_cm: shift * 100.0,
            first_touch,
            moved_at,
            steps: ep.steps,
            states: ep.states,
        })
    };
    if shift > cfg.knock_over_shift {
        return finish(ep, Outcome::KnockedOver);
    }

    // Close past the target.
    let target = frames.last().cloned().unwrap_or_default();
    let squeezed = squeeze(
        rig,
        &approach[approach.len() - 1],
        cfg.squeeze_deg.to_radians(),
    );
    let squeeze: Vec<Pose> = squeezed.iter().map(pose_of).collect();
    let n_close = steps_of(cfg.close_s);
    for s in 1..=n_close {
        let t = s as f32 / n_close as f32;
        let p: Vec<Pose> = target
            .iter()
            .zip(&squeeze)
            .map(|(a, b)| lerp_pose(a, b, t))
            .collect();
        ep.drive(&p);
    }
    if !ep.hand_contact() {
        return finish(ep, Outcome::NeverContacted);
    }

    // Lift along +z with a smooth ramp, then hold.
    let n_lift = steps_of(cfg.lift_s);
    let dz = cfg.lift_height as f32;
    for s in 1..=n_lift {
        let x = s as f32 / n_lift as f32;
        let t = x * x * (3.0 - 2.0 * x);
        let p: Vec<Pose> = squeeze.iter().map(|a| lifted(a, dz * t)).collect();
        ep.drive(&p);
    }
    let up_pose: Vec<Pose> = squeeze.iter().map(|a| lifted(a, dz)).collect();
    let gain_after_lift = f64::from(ep.com().z - rest.z);
    if gain_after_lift < cfg.success_height {
        return finish(ep, Outcome::DroppedDuringLift);
    }
    for _ in 0..steps_of(cfg.hold_s) {
        ep.drive(&up_pose);
    }
    let com = ep.com();
    if !com.is_finite() {
        return Err(SimError::Diverged(format!("object centre {com:?}")));
    }
    let held = f64::from(com.z - rest.z) >= cfg.success_height
        && ep.hand_contact()
        && !ep.touching(ep.object_collider, ep.table);
    finish(
        ep,
        if held {
            Outcome::Success
        } else {
            Outcome::SlippedDuringHold
        },
    )
}

/// The object's mass in the lift test, kg: `sim.lift_density` × its volume, at most
/// `sim.lift_max_mass`, or `sim.object_mass` where the density is 0 (or the volume is
/// not positive).
pub fn lift_mass(object: &ObjectShape, cfg: &SimConfig) -> f64 {
    let m = cfg.lift_density * object.volume;
    if m > 0.0 {
        m.min(cfg.lift_max_mass)
    } else {
        cfg.object_mass
    }
}

/// Collision group of the hand's links: they touch the object, not each other
/// (neighbouring links overlap at the joints) and not the table.
const HAND_GROUP: Group = Group::GROUP_2;
/// The table supports the object only: the hand passes through it, as the kinematic hand
/// always did (kinematic and fixed bodies never touch), so both drives judge the same
/// thing — whether the hand moves and holds the object.
const TABLE_GROUP: Group = Group::GROUP_3;

type HandBodies = (
    Vec<RigidBodyHandle>,
    Vec<(usize, ColliderHandle)>,
    Vec<(usize, usize, ImpulseJointHandle, Vector, Quat)>,
);

/// Inserts the hand at `first` (per-link poses): bodies, link colliders and, for the PD
/// drive, the motorised joints (ball joints with three motors, revolute joints with one).
fn insert_hand(w: &mut PhysicsWorld, rig: &HandRig, first: &[Pose], cfg: &SimConfig) -> HandBodies {
    let pd = cfg.hand == HandDrive::Pd;
    let n = rig.num_links();
    let groups = InteractionGroups::new(
        HAND_GROUP,
        Group::ALL ^ HAND_GROUP ^ TABLE_GROUP,
        InteractionTestMode::And,
    );
    let hulls: Vec<Vec<ColliderBuilder>> = (0..n)
        .map(|j| {
            rig.pieces()
                .iter()
                .zip(rig.hulls())
                .filter(|((k, _), _)| *k == j)
                .filter_map(|(_, h)| h.clone().map(ColliderBuilder::new))
                .collect()
        })
        .collect();
    let mut bodies = Vec::with_capacity(n);
    let mut colliders = Vec::new();
    for (j, hull) in hulls.into_iter().enumerate() {
        let anchor = rig.links[j].anchor;
        let builder = if pd && rig.links[j].parent.is_some() {
            let mut extra = MassProperties::new(
                vec3(anchor),
                cfg.finger_link_mass as f32,
                Vector::splat(cfg.finger_armature as f32),
            );
            if hull.is_empty() {
                // A link without a hull still carries its children: a small mass at its
                // joint keeps the chain well posed.
                extra += MassProperties::from_ball(cfg.hand_density as f32, 0.005)
                    .transform_by(&Pose::from_translation(vec3(anchor)));
            }
            RigidBodyBuilder::dynamic()
                .gravity_scale(0.0)
                .can_sleep(false)
                .pose(first[j])
                .additional_mass_properties(extra)
        } else {
            RigidBodyBuilder::kinematic_position_based().pose(first[j])
        };
        let b = w.insert_body(builder);
        for c in hull {
            let ch = w.insert_collider(
                c.friction(cfg.friction as f32)
                    .restitution(cfg.restitution as f32)
                    .density(cfg.hand_density as f32)
                    .collision_groups(groups),
                Some(b),
            );
            colliders.push((j, ch));
        }
        bodies.push(b);
    }
    let mut motors = Vec::new();
    if pd {
        for (child, link) in rig.links.iter().enumerate() {
            let Some(parent) = link.parent else {
                continue;
            };
            let anchor = vec3(link.anchor);
            // Both joint frames carry the joint's motor axes, the parent's rotated by
            // the planned local rotation: the error is zero on plan, and motor X/Y/Z act
            // about the frame's columns (flexion, abduction and twist for a ball joint;
            // X alone, the axis, for a revolute one).
            let frame = quat(&link.frame);
            let local = first[parent].rotation.inverse() * first[child].rotation;
            let (mut joint, axes): (GenericJoint, Vec<(JointAxis, f64, f64)>) = match link.hinge {
                Hinge::Spherical => (
                    SphericalJointBuilder::new()
                        .contacts_enabled(false)
                        .build()
                        .into(),
                    vec![
                        (JointAxis::AngX, cfg.finger_stiffness, cfg.finger_max_torque),
                        (
                            JointAxis::AngY,
                            cfg.finger_lateral_stiffness,
                            cfg.finger_max_torque,
                        ),
                        (
                            JointAxis::AngZ,
                            cfg.finger_lateral_stiffness,
                            cfg.finger_max_torque,
                        ),
                    ],
                ),
                Hinge::Revolute { effort, .. } => (
                    GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                        .contacts_enabled(false)
                        .build(),
                    vec![(JointAxis::AngX, cfg.finger_stiffness, effort)],
                ),
            };
            joint.set_local_frame1(Pose::from_parts(anchor, (local * frame).normalize()));
            joint.set_local_frame2(Pose::from_parts(anchor, frame));
            for (axis, k, bound) in axes {
                joint
                    .set_motor_model(axis, MotorModel::ForceBased)
                    .set_motor_position(axis, 0.0, k as f32, cfg.finger_damping as f32)
                    .set_motor_max_force(axis, bound as f32);
            }
            let h = w.insert_impulse_joint(bodies[parent], bodies[child], joint);
            motors.push((child, parent, h, anchor, frame));
        }
    }
    (bodies, colliders, motors)
}
