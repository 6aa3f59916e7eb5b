//! The lift test behind GSR: the object rests on a table; the hand follows the planned
//! trajectory, closes a little past its target, lifts, and holds.
//!
//! The hand is articulated as one kinematic (position-driven) rigid body per joint, each
//! carrying the convex hull of its link's vertices and following that joint's rigid
//! motion from the hand layer (DESIGN.md §9: "or use kinematic bodies per link"). The
//! hand therefore cannot be pushed back by the object: a trajectory through the object
//! shoves or knocks it over, exactly the failure the test must catch; the grip force
//! comes from the squeeze past the target and friction. Between trajectory frames link
//! poses are interpolated (slerp for rotations) at the physics rate.

use rapier3d::glamx::Quat;
use rapier3d::prelude::*;
use serde::Serialize;

use crate::{ObjectShape, SimError};
use tpgp_config::SimConfig;

/// The rigid motion of one link: `x_world = rotation · x_rest + translation`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LinkPose {
    /// Row-major rotation matrix.
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
}

/// All 16 link poses of one hand pose.
pub type HandFrame = [LinkPose; mano::NUM_JOINTS];

/// Link poses from the hand layer's `joint_rotations` and `joint_translations`, flattened
/// row-major (`[N, 16, 3, 3]` and `[N, 16, 3]` for N hand poses).
pub fn hand_frames(rotations: &[f64], translations: &[f64]) -> Result<Vec<HandFrame>, SimError> {
    let j = mano::NUM_JOINTS;
    let n = translations.len() / (3 * j);
    if rotations.len() != n * j * 9 || translations.len() != n * j * 3 {
        return Err(SimError::Input(format!(
            "link poses: {} rotation and {} translation values do not make whole [N, 16] frames",
            rotations.len(),
            translations.len()
        )));
    }
    Ok((0..n)
        .map(|i| {
            std::array::from_fn(|k| {
                let (r, t) = (
                    &rotations[(i * j + k) * 9..],
                    &translations[(i * j + k) * 3..],
                );
                LinkPose {
                    rotation: [0, 1, 2].map(|a| [0, 1, 2].map(|b| r[a * 3 + b])),
                    translation: [t[0], t[1], t[2]],
                }
            })
        })
        .collect())
}

/// The hand's collision geometry in its rest pose: per joint, the rest vertices it
/// carries most ([`crate::shapes::link_points`]).
#[derive(Debug, Clone)]
pub struct HandRig {
    pub links: Vec<(usize, Vec<[f64; 3]>)>,
}

impl HandRig {
    pub fn new(model: &mano::HandModel) -> Self {
        Self {
            links: crate::shapes::link_points(model, &model.v_template),
        }
    }
}

/// Why an episode ended as it did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Outcome {
    Success,
    /// The object was pushed (> 3 cm) or tipped (> 30°) before the hand closed.
    KnockedOver,
    /// After closing, no hand link touches the object.
    NeverContacted,
    /// The object did not come up with the hand.
    DroppedDuringLift,
    /// It came up, then fell or slid during the hold.
    SlippedDuringHold,
}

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
    links: Vec<(usize, RigidBodyHandle, ColliderHandle)>,
    steps: usize,
}

impl Episode {
    fn drive(&mut self, poses: &[Pose]) {
        for (j, b, _) in &self.links {
            self.w.bodies[*b].set_next_kinematic_position(poses[*j]);
        }
        self.w.step();
        self.steps += 1;
        if self.record_every > 0 && self.steps.is_multiple_of(self.record_every) {
            let state = SimState {
                time: self.steps as f64 * f64::from(self.w.integration_parameters.dt),
                object: link_pose_of(self.w.bodies[self.object].position()),
                links: self
                    .links
                    .iter()
                    .map(|(j, b, _)| (*j, link_pose_of(self.w.bodies[*b].position())))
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

    fn hand_contact(&self) -> bool {
        self.links
            .iter()
            .any(|(_, _, c)| self.touching(*c, self.object_collider))
    }

    fn com(&self) -> Vector {
        self.w.bodies[self.object].center_of_mass()
    }

    fn up(&self) -> Vector {
        self.w.bodies[self.object].rotation() * Vector::Z
    }
}

/// Runs one lift episode. `approach` holds the trajectory's frames (the last is the
/// target grasp) at `fps`; `squeezed` is the target closed a little further (what the
/// hand closes to before lifting). Object geometry is in world coordinates, resting on
/// the table top z = 0. With `record`, the result carries a [`SimState`] per frame.
/// Episodes share nothing: run many in parallel (rayon) for a benchmark.
pub fn lift_test(
    rig: &HandRig,
    approach: &[HandFrame],
    squeezed: &HandFrame,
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
    let bad = approach
        .iter()
        .chain(std::iter::once(squeezed))
        .flatten()
        .any(|l| {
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
        ColliderBuilder::cuboid(1.0, 1.0, 0.05).friction(cfg.table_friction as f32),
        Some(table_body),
    );
    let (obj, object_collider) = crate::insert_object(&mut w, object, cfg);
    let first: Vec<Pose> = approach[0].iter().map(pose_of).collect();
    let mut links = Vec::new();
    for (j, pts) in &rig.links {
        let pts: Vec<Vector> = pts.iter().map(|p| vec3(*p)).collect();
        let Some(c) = ColliderBuilder::convex_hull(&pts) else {
            continue;
        };
        let b = w.insert_body(RigidBodyBuilder::kinematic_position_based().pose(first[*j]));
        let ch = w.insert_collider(
            c.friction(cfg.friction as f32)
                .restitution(cfg.restitution as f32),
            Some(b),
        );
        links.push((*j, b, ch));
    }
    let steps_of = |s: f64| ((s / cfg.dt).round() as usize).max(1);
    let per_frame = steps_of(1.0 / fps);
    let mut ep = Episode {
        w,
        record_every: if record { per_frame } else { 0 },
        states: Vec::new(),
        object: obj,
        object_collider,
        table,
        links,
        steps: 0,
    };

    // Settle the object on the table with the hand at its start pose.
    for _ in 0..steps_of(cfg.settle_s) {
        ep.drive(&first);
    }
    let rest = ep.com();
    let rest_up = ep.up();

    // Approach: follow the trajectory at `fps`.
    let frames: Vec<Vec<Pose>> = approach
        .iter()
        .map(|f| f.iter().map(pose_of).collect())
        .collect();
    for pair in frames.windows(2) {
        for s in 1..=per_frame {
            let t = s as f32 / per_frame as f32;
            let p: Vec<Pose> = pair[0]
                .iter()
                .zip(&pair[1])
                .map(|(a, b)| lerp_pose(a, b, t))
                .collect();
            ep.drive(&p);
        }
    }
    let after = ep.com();
    let push = ((after.x - rest.x).powi(2) + (after.y - rest.y).powi(2)).sqrt();
    let tilt = rest_up.dot(ep.up()).clamp(-1.0, 1.0).acos().to_degrees();
    let finish = |ep: Episode, outcome: Outcome| {
        let gain = f64::from(ep.com().z - rest.z) * 100.0;
        Ok(LiftResult {
            outcome,
            success: outcome == Outcome::Success,
            height_gain_cm: gain,
            approach_push_cm: f64::from(push) * 100.0,
            approach_tilt_deg: f64::from(tilt),
            steps: ep.steps,
            states: ep.states,
        })
    };
    if push > 0.03 || tilt > 30.0 {
        return finish(ep, Outcome::KnockedOver);
    }

    // Close past the target.
    let target = frames.last().cloned().unwrap_or_default();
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
