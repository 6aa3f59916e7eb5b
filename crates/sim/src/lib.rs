//! Physics evaluation with rapier3d: how well does a grasp hold?
//!
//! - [`simulation_displacement`] — GraspTTA's SD protocol: the hand is fixed, the object
//!   is dynamic (1 kg, friction 3) under gravity with 1/240 s steps; SD is how far the
//!   object's centre of mass moves, after GraspTTA's 35 steps and after a longer hold.
//! - [`lift_test`] — the lift test behind GSR: table, approach along the planned
//!   trajectory, a squeeze past the target, a 20 cm lift and a hold; per-episode outcome.
//!
//! World convention: z is up (objects stand on z = 0), gravity −9.81 m/s² along z.
//! Rapier lessons applied (measured on this project's objects): contact recycling off (it rocks convex objects
//! forever), object colliders from V-HACD without convex-hull approximation and with the
//! mass set explicitly (overlapping parts would inflate it), hand links as convex hulls of
//! each link's posed vertices.
//!
//! **Invariant:** `sim` judges grasps and trajectories; it never plans.

pub mod hull;
pub mod lift;
pub mod rig;
pub mod shapes;

use rapier3d::prelude::*;
use serde::Serialize;

use tpgp_config::SimConfig;

pub use lift::{LiftResult, MOVED_SHIFT, Outcome, SimState, lift_mass, lift_test};
pub use rig::{HandFrame, HandRig, Hinge, LinkPose, RigLink, RobotRig, hand_frames, squeeze};
pub use shapes::{ObjectShape, hand_link_hulls, mean_shift};

/// Gravity, m/s², along −z.
pub const GRAVITY: f64 = 9.81;

/// Errors of the physics evaluation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{0}")]
    Input(String),
    #[error("the simulation became non-finite ({0})")]
    Diverged(String),
}

/// Result of the simulation-displacement test.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Displacement {
    /// Centre-of-mass displacement after `sd_steps` steps (GraspTTA: 35 at 1/240 s), cm.
    pub sd_cm: f64,
    /// The same after `sd_hold_s` seconds, cm.
    pub sd_hold_cm: f64,
    pub steps: usize,
    pub hold_steps: usize,
}

fn v(p: [f64; 3]) -> Vector {
    Vector::new(p[0] as f32, p[1] as f32, p[2] as f32)
}

/// An empty world with this crate's conventions: gravity along −z, the config's step,
/// contact recycling off.
pub(crate) fn new_world(cfg: &SimConfig) -> PhysicsWorld {
    PhysicsWorld {
        gravity: Vector::new(0.0, 0.0, -GRAVITY as f32),
        integration_parameters: IntegrationParameters {
            dt: cfg.dt as f32,
            contact_recycling: false,
            // Rapier sweeps every fast dynamic body against fixed colliders whether or not
            // its CCD is enabled; here that is the finger links against the table, which
            // they never touch (60 % of the synthesiser's lift tests, whose reaches start
            // 12–25 cm out, profiled). Without the
            // object's CCD the world has none.
            max_ccd_substeps: usize::from(cfg.object_ccd),
            ..IntegrationParameters::default()
        },
        ..PhysicsWorld::default()
    }
}

/// The object as one dynamic body at its mesh's pose, its mass (kg) set explicitly.
pub(crate) fn insert_object(
    w: &mut PhysicsWorld,
    object: &ObjectShape,
    mass: f64,
    cfg: &SimConfig,
) -> (RigidBodyHandle, ColliderHandle) {
    let body = w.insert_body(RigidBodyBuilder::dynamic().ccd_enabled(cfg.object_ccd));
    let c = ColliderBuilder::new(object.collider().clone())
        .mass(mass as f32)
        .friction(cfg.friction as f32)
        .restitution(cfg.restitution as f32);
    let collider = w.insert_collider(c, Some(body));
    (body, collider)
}

/// A world with the hand's links as fixed convex colliders and the object as one dynamic
/// body at its mesh's pose.
fn world(
    hand_links: &[Vec<[f64; 3]>],
    object: &ObjectShape,
    cfg: &SimConfig,
) -> Result<(PhysicsWorld, RigidBodyHandle), SimError> {
    let mut w = new_world(cfg);
    let hand = w.insert_body(RigidBodyBuilder::fixed());
    let mut links = 0;
    for pts in hand_links {
        let pts: Vec<Vector> = pts.iter().map(|p| v(*p)).collect();
        if let Some(c) = ColliderBuilder::convex_hull(&pts) {
            w.insert_collider(
                c.friction(cfg.friction as f32)
                    .restitution(cfg.restitution as f32),
                Some(hand),
            );
            links += 1;
        }
    }
    if links == 0 {
        return Err(SimError::Input(
            "the hand has no link with a usable convex hull".into(),
        ));
    }
    let (body, _) = insert_object(&mut w, object, cfg.object_mass, cfg);
    Ok((w, body))
}

fn com(w: &PhysicsWorld, b: RigidBodyHandle) -> [f64; 3] {
    let c = w.bodies[b].center_of_mass();
    [f64::from(c.x), f64::from(c.y), f64::from(c.z)]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// GraspTTA's simulation displacement of `object` held by a fixed hand.
pub fn simulation_displacement(
    hand_links: &[Vec<[f64; 3]>],
    object: &ObjectShape,
    cfg: &SimConfig,
) -> Result<Displacement, SimError> {
    let (mut w, body) = world(hand_links, object, cfg)?;
    let start = com(&w, body);
    let hold_steps = (cfg.sd_hold_s / cfg.dt).round() as usize;
    let mut sd = f64::NAN;
    for step in 1..=hold_steps.max(cfg.sd_steps) {
        w.step();
        if step == cfg.sd_steps {
            sd = dist(com(&w, body), start);
        }
    }
    let end = com(&w, body);
    if end.iter().any(|x| !x.is_finite()) || !sd.is_finite() {
        return Err(SimError::Diverged(format!("object centre {end:?}")));
    }
    Ok(Displacement {
        sd_cm: sd * 100.0,
        sd_hold_cm: dist(end, start) * 100.0,
        steps: cfg.sd_steps,
        hold_steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mesh::TriMesh;

    #[test]
    fn a_world_without_the_objects_ccd_has_no_ccd_at_all() {
        let off = new_world(&SimConfig::default());
        assert_eq!(off.integration_parameters.max_ccd_substeps, 0);
        let on = new_world(&SimConfig {
            object_ccd: true,
            ..SimConfig::default()
        });
        assert_eq!(
            on.integration_parameters.max_ccd_substeps,
            IntegrationParameters::default().max_ccd_substeps
        );
    }

    #[test]
    fn the_object_weighs_what_the_config_says_even_when_decomposed() {
        let mug = &sdf_free_mug();
        let shape = ObjectShape::new(mug, "mug", SimConfig::default().hull_vertices).unwrap();
        assert!(shape.parts > 1, "a mug is concave: {} parts", shape.parts);
        let cfg = SimConfig::default();
        let cage = vec![vec![
            [1.0, 1.0, 1.0],
            [1.1, 1.0, 1.0],
            [1.0, 1.1, 1.0],
            [1.0, 1.0, 1.1],
        ]];
        let (w, b) = world(&cage, &shape, &cfg).unwrap();
        assert!((f64::from(w.bodies[b].mass()) - cfg.object_mass).abs() < 1e-4);
    }

    /// A mug-like concave solid: a box with a box-shaped well (no sdf dependency here).
    fn sdf_free_mug() -> TriMesh {
        use mesh::primitives::cuboid;
        // Five boxes glued into a cup: bottom and four walls.
        let parts = [
            cuboid([-0.04, -0.04, 0.0], [0.04, 0.04, 0.01]),
            cuboid([-0.04, -0.04, 0.01], [-0.03, 0.04, 0.09]),
            cuboid([0.03, -0.04, 0.01], [0.04, 0.04, 0.09]),
            cuboid([-0.03, -0.04, 0.01], [0.03, -0.03, 0.09]),
            cuboid([-0.03, 0.03, 0.01], [0.03, 0.04, 0.09]),
        ];
        // Their union as one closed surface via voxels → implicit polygonisation.
        let inside = |p: [f64; 3]| -> f64 {
            parts
                .iter()
                .map(|b| {
                    let (lo, hi) = b.bounds().unwrap();
                    let q = [0, 1, 2]
                        .map(|k| (p[k] - 0.5 * (lo[k] + hi[k])).abs() - 0.5 * (hi[k] - lo[k]));
                    let o = q.map(|x| x.max(0.0));
                    (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt()
                        + q[0].max(q[1]).max(q[2]).min(0.0)
                })
                .fold(f64::INFINITY, f64::min)
        };
        mesh::implicit::polygonise(inside, [-0.04, -0.04, 0.0], [0.04, 0.04, 0.09], 0.002)
    }
}
