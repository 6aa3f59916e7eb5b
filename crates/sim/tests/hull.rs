//! The faster support search ([`sim::hull::FastHull`]) against rapier's own scan: the
//! same vertex for every direction, and lift episodes that step bit for bit the same.

mod common;

use rapier3d::parry::shape::ConvexPolyhedron;
use rapier3d::parry::utils::point_cloud_support_point_id;
use rapier3d::prelude::*;
use sim::ObjectShape;
use sim::hull::FastHull;
use tpgp_config::SimConfig;

/// A closed surface polygonised from a signed distance (fine: thousands of hull vertices).
fn implicit(f: impl Fn([f64; 3]) -> f64, lo: [f64; 3], hi: [f64; 3]) -> mesh::TriMesh {
    mesh::implicit::polygonise(f, lo, hi, 0.0015)
}

/// A standing cylinder of the test grasp's radius, polygonised: one hull of many
/// vertices with flat caps (ties for vertical directions).
fn fine_cylinder() -> mesh::TriMesh {
    implicit(common::cyl_sdf, [-0.03, -0.03, -0.005], [0.03, 0.03, 0.125])
}

/// A cup of the cylinder's outer radius with a well: concave, so a compound.
fn cup() -> mesh::TriMesh {
    let (ro, ri) = (common::R, common::R - 0.006);
    implicit(
        |p| {
            let rr = (p[0] * p[0] + p[1] * p[1]).sqrt();
            let outer = (rr - ro).max(-p[2]).max(p[2] - common::H);
            let inner = (rr - ri).max(0.006 - p[2]);
            outer.max(-inner)
        },
        [-0.03, -0.03, -0.005],
        [0.03, 0.03, common::H + 0.005],
    )
}

/// Directions that tie (axes, diagonals, a cap's normal), random ones, and ones of
/// extreme or broken size.
fn directions() -> Vec<Vector> {
    let mut d = Vec::new();
    for x in [-1.0f32, 0.0, 1.0] {
        for y in [-1.0f32, 0.0, 1.0] {
            for z in [-1.0f32, 0.0, 1.0] {
                d.push(Vector::new(x, y, z));
            }
        }
    }
    // A fixed linear congruential sequence: no dependency, the same every run.
    let mut s: u64 = 0x2545_F491_4F6C_DD1D;
    let mut u = || {
        s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    for _ in 0..3000 {
        d.push(Vector::new(u(), u(), u()));
    }
    let unit = d.clone();
    for scale in [1e-30f32, 1e-12, 1e12, 1e30] {
        d.extend(unit.iter().take(60).map(|v| *v * scale));
    }
    d.extend([
        Vector::new(f32::NAN, 0.0, 1.0),
        Vector::new(0.0, f32::NAN, 0.0),
        Vector::new(f32::INFINITY, 0.0, 0.0),
        Vector::new(f32::NEG_INFINITY, 1.0, 0.0),
        Vector::new(f32::INFINITY, f32::NEG_INFINITY, 1.0),
        Vector::new(f32::MAX, f32::MAX, f32::MAX),
    ]);
    d
}

fn hulls(shape: &SharedShape) -> Vec<ConvexPolyhedron> {
    match shape.as_compound() {
        Some(c) => c
            .shapes()
            .iter()
            .filter_map(|(_, s)| s.as_convex_polyhedron().cloned())
            .collect(),
        None => shape.as_convex_polyhedron().cloned().into_iter().collect(),
    }
}

#[test]
fn the_support_vertex_is_rapiers_for_every_direction() {
    let cyl = ObjectShape::new(&fine_cylinder(), "cylinder", 0).unwrap();
    let cup = ObjectShape::new(&cup(), "cup", 0).unwrap();
    // A ball's hull: every surface vertex on it (the largest kind the benchmark has).
    let r = 0.04;
    let ball = implicit(
        |p| (p[0] * p[0] + p[1] * p[1] + (p[2] - r) * (p[2] - r)).sqrt() - r,
        [-r, -r, 0.0],
        [r, r, 2.0 * r],
    );
    let ball = ObjectShape::new(&ball, "ball", 0).unwrap();
    let mut polys = hulls(ball.shape());
    polys.extend(hulls(cyl.shape()));
    polys.extend(hulls(cup.shape()));
    // A box (fewer points than a block) and a cloud's hull (random order in space).
    let b = mesh::primitives::cuboid([-0.02, -0.01, 0.0], [0.02, 0.01, 0.05]);
    let pts: Vec<Vector> = b
        .vertices
        .iter()
        .map(|p| Vector::new(p[0] as f32, p[1] as f32, p[2] as f32))
        .collect();
    polys.push(ConvexPolyhedron::from_convex_hull(&pts).unwrap());
    let sizes: Vec<usize> = polys.iter().map(|p| p.points().len()).collect();
    assert!(
        sizes.iter().any(|&n| n > 5000),
        "a hull of thousands of vertices is checked: {sizes:?}"
    );
    assert!(polys.len() > 3, "the cup's parts are checked: {sizes:?}");
    let dirs = directions();
    let mut ties = 0;
    for p in &polys {
        let fast = FastHull::new(p.clone());
        for d in &dirs {
            let want = point_cloud_support_point_id(*d, p.points());
            let got = fast.support_index(*d);
            assert_eq!(
                got,
                want,
                "direction {d:?} on a hull of {} points",
                p.points().len()
            );
            let best = p.points()[want].dot(*d);
            ties += usize::from(p.points().iter().filter(|q| q.dot(*d) == best).count() > 1);
        }
    }
    // The tie-break (the lowest index) was exercised, not only unique maxima.
    assert!(ties > 100, "{ties} directions with tied maxima");
}

#[test]
fn lift_episodes_step_bit_for_bit_as_with_rapiers_hulls() {
    let s = common::setup();
    let cfg = SimConfig::default();
    let palm = common::palm_target(&s);
    let hp = common::grasp(&s, palm);
    for (name, mesh) in [("cylinder", fine_cylinder()), ("cup", cup())] {
        let obj = ObjectShape::new(&mesh, name, 0).unwrap();
        let fast = common::episode_on(&s, palm, &hp, &cfg, true, &obj);
        let plain = common::episode_on(&s, palm, &hp, &cfg, true, &obj.clone().with_rapier_hulls());
        assert!(
            fast.first_touch.is_some() && !fast.states.is_empty(),
            "{name}: the hand touched the object"
        );
        assert_eq!(fast, plain, "{name}");
    }
}

#[test]
fn the_bounding_box_is_rapiers_to_the_bit_at_any_pose() {
    let r = 0.04;
    let ball = implicit(
        |p| (p[0] * p[0] + p[1] * p[1] + (p[2] - r) * (p[2] - r)).sqrt() - r,
        [-r, -r, 0.0],
        [r, r, 2.0 * r],
    );
    let mut polys = hulls(ObjectShape::new(&ball, "ball", 0).unwrap().shape());
    polys.extend(hulls(ObjectShape::new(&cup(), "cup", 0).unwrap().shape()));
    let rig = sim::HandRig::new(mano::open_hand());
    polys.extend(
        rig.hulls()
            .iter()
            .flatten()
            .filter_map(|h| h.as_shape::<FastHull>())
            .map(|f| f.polyhedron().clone()),
    );
    let mut s: u64 = 7;
    let mut u = || {
        s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    let mut poses = vec![Pose::IDENTITY];
    for _ in 0..200 {
        // A unit quaternion (normalised by glam, as rapier's bodies keep theirs) and a
        // translation up to a metre.
        let q = rapier3d::glamx::Quat::from_xyzw(u(), u(), u(), u()).normalize();
        poses.push(Pose::from_parts(Vector::new(u(), u(), u()), q));
    }
    for p in &polys {
        let fast = FastHull::new(p.clone());
        for pos in &poses {
            let (a, b) = (fast.compute_aabb(pos), p.aabb(pos));
            let bits = |v: Vector| [v.x, v.y, v.z].map(f32::to_bits);
            assert_eq!(
                (bits(a.mins), bits(a.maxs)),
                (bits(b.mins), bits(b.maxs)),
                "a hull of {} points at {pos:?}",
                p.points().len()
            );
        }
    }
}
