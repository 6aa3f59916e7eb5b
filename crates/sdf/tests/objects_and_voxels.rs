//! The procedural object set, and the voxeliser against parry point tests and analytic
//! volumes.

use mesh::primitives::{cuboid, icosphere, torus};
use mesh::voxel::{Grid, overlap_volume, solid_volume, voxelise};
use sdf::ExactSdf;
use std::f64::consts::PI;

#[test]
fn default_objects_are_valid_real_sized_and_deterministic() {
    let a = sdf::objects::default_set(0);
    let b = sdf::objects::default_set(0);
    let c = sdf::objects::default_set(1);
    assert_eq!(a.len(), 10);
    for ((x, y), z) in a.iter().zip(&b).zip(&c) {
        assert_eq!(x.mesh, y.mesh, "{}: same seed, different mesh", x.name);
        assert_ne!(x.mesh, z.mesh, "{}: the seed changes nothing", x.name);
        let r = mesh::validate::check(&x.mesh, &Default::default());
        assert!(r.is_valid(), "{}: {}", x.name, r.error_summary());
        assert!(r.defects.is_empty(), "{}: {:?}", x.name, r.defects);
        let t = x.mesh.topology();
        assert_eq!(t.components, 1, "{}", x.name);
        // Household sizes: 1.5–25 cm across; standing on z = 0.
        let (lo, hi) = x.mesh.bounds().unwrap();
        let size = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
        assert!((0.015..0.25).contains(&size), "{}: {size} m", x.name);
        assert!(
            lo[2].abs() < 2e-3,
            "{} does not stand on z = 0: {}",
            x.name,
            lo[2]
        );
    }
    // The mug is the one object of genus 1 (its handle); the others are genus 0.
    for o in &a {
        let genus = (2 - o.mesh.topology().euler_characteristic) / 2;
        assert_eq!(genus, i64::from(o.name == "mug"), "{}", o.name);
    }
}

#[test]
fn family_objects_are_valid_on_the_table_varied_and_nested_across_sizes() {
    let fams = sdf::objects::families();
    assert!(fams.len() >= 15);
    let two = sdf::objects::family_set(0, 2);
    let three = sdf::objects::family_set(0, 3);
    assert_eq!(three.len(), 3 * fams.len());
    // A family's first objects are the same in a larger set.
    for o in &two {
        let same = three.iter().find(|x| x.name == o.name).unwrap();
        assert_eq!(same.mesh, o.mesh, "{}", o.name);
    }
    for o in &three {
        let r = mesh::validate::check(&o.mesh, &Default::default());
        assert!(r.is_valid(), "{}: {}", o.name, r.error_summary());
        assert_eq!(o.mesh.topology().components, 1, "{}", o.name);
        assert!(o.name.starts_with(&o.family), "{}", o.name);
        let (lo, hi) = o.mesh.bounds().unwrap();
        assert!(lo[2].abs() < 1e-12, "{}: lowest point {}", o.name, lo[2]);
        for k in 0..2 {
            assert!((lo[k] + hi[k]).abs() < 1e-12, "{}: not centred", o.name);
        }
        // 2 cm to 30 cm across, with a positive volume.
        let size = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
        assert!((0.02..0.30).contains(&size), "{}: {size} m", o.name);
        assert!(o.mesh.signed_volume() > 0.0, "{}", o.name);
        // Genus: one hole for mugs (the handle) and rings.
        let genus = (2 - o.mesh.topology().euler_characteristic) / 2;
        let holed = o.family == "mug" || o.family == "ring";
        assert_eq!(genus, i64::from(holed), "{}", o.name);
    }
    // Within a family, the proportions vary (not scaled copies of one shape), except for
    // the one-parameter balls and fruit, whose sizes do.
    for f in fams
        .iter()
        .filter(|f| f.name != "ball" && f.name != "fruit")
    {
        let of: Vec<_> = three.iter().filter(|o| o.family == f.name).collect();
        let ratio = |o: &&sdf::objects::Object| {
            let (lo, hi) = o.mesh.bounds().unwrap();
            (hi[2] - lo[2]) / (hi[0] - lo[0])
        };
        let (a, b) = (ratio(&of[0]), ratio(&of[1]));
        assert!((a / b - 1.0).abs() > 1e-3, "{}: same proportions", f.name);
    }
}

#[test]
fn plates_stand_on_a_foot_with_the_rim_clear_of_the_table() {
    for o in sdf::objects::family_set(0, 3)
        .iter()
        .filter(|o| o.family == "plate")
    {
        let rho = |v: &[f64; 3]| v[0].hypot(v[1]);
        let outer = o.mesh.vertices.iter().map(rho).fold(0.0, f64::max);
        // Only the foot (half the radius) rests on the table.
        let foot = o
            .mesh
            .vertices
            .iter()
            .filter(|v| v[2] < 1e-3)
            .map(rho)
            .fold(0.0, f64::max);
        assert!(foot < 0.55 * outer, "{}: {foot} of {outer}", o.name);
        // The rim's underside stands more than a centimetre clear.
        let rim = o
            .mesh
            .vertices
            .iter()
            .filter(|v| rho(v) > 0.97 * outer)
            .map(|v| v[2])
            .fold(f64::INFINITY, f64::min);
        assert!(rim > 0.01, "{}: rim at {rim} m", o.name);
    }
}

#[test]
fn can_volume_matches_its_analytic_shape() {
    let set = sdf::objects::default_set(0);
    let can = &set[0];
    let sdf::objects::Kind::Can {
        radius: r,
        height: h,
    } = can.kind
    else {
        panic!()
    };
    // A cylinder whose two rims are rounded by 3 mm. Each rounding removes the corner
    // spandrel (area rr²(1 − π/4), centroid (10 − 3π)/(3(4 − π))·rr from each edge),
    // revolved about the axis (Pappus).
    let rr = 0.003;
    let c = (10.0 - 3.0 * PI) / (3.0 * (4.0 - PI));
    let missing = 2.0 * 2.0 * PI * (r - c * rr) * rr * rr * (1.0 - PI / 4.0);
    let exact = PI * r * r * h - missing;
    let v = can.mesh.signed_volume();
    // Surface nets at 1.5 mm and simplification cut a little off convex surfaces.
    assert!((v / exact - 1.0).abs() < 0.005, "{v} vs {exact}");
}

#[test]
fn voxels_agree_with_parry_point_tests() {
    for o in sdf::objects::default_set(0).iter().take(5) {
        let exact = ExactSdf::new(&o.mesh, &o.name).unwrap();
        let (lo, hi) = o.mesh.bounds().unwrap();
        let g = Grid::covering(lo, hi, 0.005);
        let vox = voxelise(&o.mesh, &g);
        let mut disagree = 0;
        for k in 0..g.dims[2] {
            for j in 0..g.dims[1] {
                for i in 0..g.dims[0] {
                    let inside = exact.distance(g.centre(i, j, k)) < 0.0;
                    if inside != vox[g.index(i, j, k)] {
                        // Only centres within float noise of the surface may differ.
                        assert!(
                            exact.distance(g.centre(i, j, k)).abs() < 1e-6,
                            "{} voxel {i},{j},{k}",
                            o.name
                        );
                        disagree += 1;
                    }
                }
            }
        }
        assert!(disagree <= 2, "{}: {disagree} voxels disagree", o.name);
    }
}

/// Volume of the lens where spheres of radii R and r, centres d apart, overlap.
fn lens(rb: f64, rs: f64, d: f64) -> f64 {
    PI * (rb + rs - d).powi(2)
        * (d * d + 2.0 * d * rs - 3.0 * rs * rs + 2.0 * d * rb + 6.0 * rs * rb - 3.0 * rb * rb)
        / (12.0 * d)
}

#[test]
fn sphere_sphere_lens_volume_is_within_the_voxel_bound() {
    let h = 0.005;
    let (rb, rs) = (0.05, 0.04);
    for d in [0.03, 0.06, 0.08] {
        let a = icosphere([0.0, 0.0, 0.0], rb, 5);
        let b = icosphere([d, 0.0013, -0.0021], rs, 5);
        let v = overlap_volume(&a, &b, h);
        let exact = lens(rb, rs, d);
        // Counting voxel centres: error ≲ (area of the lens surface) × h / 2. The lens
        // surface is at most the smaller sphere's area.
        let bound = 4.0 * PI * rs * rs * h / 2.0;
        println!(
            "lens d = {d}: voxels {:.2} cm³, analytic {:.2} cm³",
            v * 1e6,
            exact * 1e6
        );
        assert!(
            (v - exact).abs() < bound,
            "d = {d}: {v} vs {exact} (bound {bound})"
        );
    }
    // Apart: exactly zero.
    let a = icosphere([0.0; 3], rb, 3);
    let b = icosphere([0.2, 0.0, 0.0], rs, 3);
    assert_eq!(overlap_volume(&a, &b, h), 0.0);
}

#[test]
fn torus_sphere_and_box_box_overlaps() {
    let h = 0.005;
    // A ball centred on the torus' tube circle: the overlap is about the ball's part
    // inside the tube. Compare with a fine (1 mm) voxel count of the same pair.
    let t = torus([0.0; 3], 0.06, 0.02, 128, 48);
    let s = icosphere([0.06, 0.0, 0.0], 0.025, 5);
    let coarse = overlap_volume(&t, &s, h);
    let fine = overlap_volume(&t, &s, 0.001);
    assert!(
        (coarse - fine).abs() < 4.0 * PI * 0.025f64.powi(2) * h / 2.0,
        "{coarse} vs {fine}"
    );
    assert!(fine > 0.0 && fine < 4.0 / 3.0 * PI * 0.025f64.powi(3));
    // Box–box: 4 × 3 × 2 cm overlap of two offset boxes, off the lattice.
    let a = cuboid([0.0011, 0.0, 0.0], [0.1011, 0.1, 0.1]);
    let b = cuboid([0.0611, 0.07, 0.08], [0.2, 0.2, 0.2]);
    let exact = 0.04 * 0.03 * 0.02;
    let v = overlap_volume(&a, &b, h);
    assert!(
        (v - exact).abs() <= 2.0 * (0.04 * 0.03 + 0.03 * 0.02 + 0.04 * 0.02) * h / 2.0,
        "{v} vs {exact}"
    );
    assert!((solid_volume(&a, h) - 1e-3).abs() < 1e-3 * 0.05);
}
