//! Metrics against analytic answers.

use mesh::primitives::{cuboid, icosphere};
use metrics::{
    VoxelisedObject, contact, jerk_profile, penetration_volumes, penetration_volumes_of_solids,
    smooth_error, thirds,
};
use sdf::ExactSdf;

#[test]
fn smooth_error_of_a_cubic_is_its_third_derivative() {
    // x(t) = a t³ + b t² + c t + d per coordinate: x''' = 6a exactly, and the third
    // finite difference of a cubic is exact too.
    let fps = 30.0;
    let a = [0.2, -0.1, 0.05];
    let frames: Vec<Vec<[f64; 3]>> = (0..41)
        .map(|i| {
            let t = i as f64 / fps;
            (0..21)
                .map(|j| {
                    [0, 1, 2].map(|c| a[c] * t.powi(3) + 0.3 * t * t - 0.7 * t + j as f64 * 0.01)
                })
                .collect()
        })
        .collect();
    let se = smooth_error(&frames, fps).unwrap();
    let expect = 6.0 * (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt() * 100.0;
    assert!(
        (se - expect).abs() < 1e-6 * expect,
        "{se} vs {expect} cm/s³"
    );
    // A linear trajectory is perfectly smooth.
    let lin: Vec<Vec<[f64; 3]>> = (0..10)
        .map(|i| vec![[i as f64 * 0.01, 0.0, 0.0]; 21])
        .collect();
    assert!(smooth_error(&lin, fps).unwrap().abs() < 1e-9);
    assert!(smooth_error(&lin[..3], fps).is_err());
}

#[test]
fn the_jerk_profile_places_a_jolt_in_its_windows_and_thirds_average_them() {
    // One keypoint at rest, then a step of 1 mm at frame 10: its first difference is one
    // spike, so the third difference is that spike's second difference, +1, −2, +1 mm,
    // in windows 7–9, and 0 elsewhere.
    let fps = 30.0;
    let frames: Vec<Vec<[f64; 3]>> = (0..31)
        .map(|i| vec![[if i >= 10 { 0.001 } else { 0.0 }, 0.0, 0.0]])
        .collect();
    let w = jerk_profile(&frames, fps).unwrap();
    assert_eq!(w.len(), 28);
    let unit = 0.001 * fps.powi(3) * 100.0;
    for (k, v) in w.iter().enumerate() {
        let expect = match k {
            7 | 9 => unit,
            8 => 2.0 * unit,
            _ => 0.0,
        };
        assert!(
            (v - expect).abs() < 1e-9 * unit,
            "window {k}: {v} vs {expect}"
        );
    }
    let se = smooth_error(&frames, fps).unwrap();
    assert!((se - 4.0 * unit / 28.0).abs() < 1e-9 * unit);
    // 28 windows: thirds 0..9, 9..18, 18..28; windows 7 and 8 in the first, 9 in the
    // second.
    let t = thirds(&w);
    assert!((t[0] - 3.0 * unit / 9.0).abs() < 1e-9 * unit, "{t:?}");
    assert!((t[1] - unit / 9.0).abs() < 1e-9 * unit, "{t:?}");
    assert_eq!(t[2], 0.0);
    // Fewer windows than thirds: each third is some window, never empty.
    assert_eq!(thirds(&[2.0]), [2.0; 3]);
    assert_eq!(thirds(&[1.0, 4.0]), [1.0, 1.0, 4.0]);
    assert_eq!(thirds(&[]), [0.0; 3]);
}

#[test]
fn penetration_volumes_of_a_ball_passing_through_a_box() {
    // A 2 cm-radius ball moving along x through a 10 cm box: inside frames overlap by
    // the ball's volume, outside frames by nothing.
    let boxm = cuboid([0.0; 3], [0.1, 0.1, 0.1]);
    let obj = VoxelisedObject::new(&boxm, 0.005).unwrap();
    let xs = [-0.05, 0.05, 0.2];
    let frames: Vec<_> = xs
        .iter()
        .map(|x| icosphere([*x, 0.05, 0.05], 0.02, 4))
        .collect();
    let pv = penetration_volumes(&frames, &obj).unwrap();
    let ball = 4.0 / 3.0 * std::f64::consts::PI * 0.02f64.powi(3) * 1e6;
    assert_eq!(pv.per_frame_cm3[0], 0.0);
    assert_eq!(pv.per_frame_cm3[2], 0.0);
    // Voxel-centre counting: error ≲ surface area × h / 2.
    let bound = 4.0 * std::f64::consts::PI * 0.02f64.powi(2) * 0.005 / 2.0 * 1e6;
    assert!(
        (pv.per_frame_cm3[1] - ball).abs() < bound,
        "{} vs {ball}",
        pv.per_frame_cm3[1]
    );
    assert!((pv.tpv_cm3 - pv.per_frame_cm3[1] / 3.0).abs() < 1e-12);
    assert_eq!(pv.gpv_cm3, 0.0);
    // Same as the mesh crate's pairwise overlap.
    let direct = mesh::voxel::overlap_volume(&frames[1], &boxm, 0.005) * 1e6;
    assert_eq!(direct, pv.per_frame_cm3[1]);
}

#[test]
fn a_hand_of_overlapping_solids_counts_each_object_voxel_once() {
    // A robot hand's link solids overlap each other. The object: a 10 cm box a quarter
    // voxel off the lattice (cells 0..=19 per axis have their centres inside). Two hand
    // solids: one over x > 5 cm (cells 10..=19 along x: 10 × 20 × 20), one over
    // y > 5 cm (20 × 10 × 20); they share 10 × 10 × 20 cells, so the union is
    // 4000 + 4000 − 2000 = 6000 cells, where summing the parts would count 8000.
    let h = 0.005;
    let q = 0.25 * h;
    let obj = VoxelisedObject::new(&cuboid([q; 3], [0.1 + q; 3]), h).unwrap();
    let a = cuboid([0.0501, -0.05, -0.05], [0.2, 0.2, 0.2]);
    let b = cuboid([-0.05, 0.0501, -0.05], [0.2, 0.2, 0.2]);
    let cell = h.powi(3);
    let union = obj.overlaps_union(&[a.clone(), b.clone()]);
    assert!(
        (union[0] - 6000.0 * cell).abs() < 1e-12,
        "{}",
        union[0] / cell
    );
    assert!((obj.overlap(&a) - 4000.0 * cell).abs() < 1e-12);
    assert!((obj.overlap(&b) - 4000.0 * cell).abs() < 1e-12);
    // Surface voxels in the union: the object's outer layer (21³ − 19³ cells of its
    // 21³-cell grid) with x ≥ 10 or y ≥ 10 = all minus the x, y < 10 corner block
    // (10 × 10 × 21 cells, of which the 9 × 9 × 19 interior ones are not on the surface).
    let shell = (21 * 21 * 21 - 19 * 19 * 19) - (10 * 10 * 21 - 9 * 9 * 19);
    assert!(
        (union[1] - shell as f64 * cell).abs() < 1e-12,
        "{}",
        union[1] / cell
    );
    // A trajectory: the two solids, then both far away; TPV is the mean, GPV the last.
    let away = vec![cuboid([0.3; 3], [0.4; 3]), cuboid([0.35; 3], [0.45; 3])];
    let pv = penetration_volumes_of_solids(&[vec![a, b], away], &obj).unwrap();
    assert!((pv.per_frame_cm3[0] - 6000.0 * cell * 1e6).abs() < 1e-9);
    assert_eq!(pv.gpv_cm3, 0.0);
    assert!((pv.tpv_cm3 - 3000.0 * cell * 1e6).abs() < 1e-9);
    assert!(penetration_volumes_of_solids(&[], &obj).is_err());
}

#[test]
fn graspttas_surface_voxel_volume_counts_the_shell_inside_the_hand() {
    // The object: a 10 cm box a quarter voxel off the lattice, so its surface voxels are
    // exactly the outer layer of its 21³ cells. The "hand": a box over its half x > 5 cm.
    // Inside the hand: cells 10..=20 along x — the far face (21²) and ten rings
    // (21² − 19²) of surface voxels. Solid voxels count by centre: cells 0..=19 per axis
    // have theirs inside the box, so 10 × 20² of them are inside the hand.
    let h = 0.005;
    let q = 0.25 * h;
    let obj = VoxelisedObject::new(&cuboid([q; 3], [0.1 + q; 3]), h).unwrap();
    let hand = cuboid([0.0501, -0.05, -0.05], [0.2, 0.2, 0.2]);
    let pv = penetration_volumes(std::slice::from_ref(&hand), &obj).unwrap();
    let cell = h.powi(3) * 1e6;
    let shell = (21 * 21 + 10 * (21 * 21 - 19 * 19)) as f64 * cell;
    assert!(
        (pv.gpv_surface_cm3 - shell).abs() < 1e-9,
        "{}",
        pv.gpv_surface_cm3
    );
    assert!((pv.gpv_cm3 - (10 * 20 * 20) as f64 * cell).abs() < 1e-9);
    assert_eq!(pv.tpv_surface_cm3, pv.gpv_surface_cm3);
    // Apart: nothing.
    let away = cuboid([0.3; 3], [0.4; 3]);
    let pv = penetration_volumes(&[away], &obj).unwrap();
    assert_eq!(pv.gpv_surface_cm3, 0.0);
}

#[test]
fn contact_uses_the_five_millimetre_tolerance() {
    let boxm = cuboid([0.0; 3], [0.1, 0.1, 0.1]);
    let s = ExactSdf::new(&boxm, "box").unwrap();
    let near = contact(&[[0.104, 0.05, 0.05], [0.2, 0.2, 0.2]], &s, 0.005);
    assert!(near.in_contact && near.max_depth_cm == 0.0);
    assert!((near.min_distance_cm - 0.4).abs() < 1e-4);
    let far = contact(&[[0.106, 0.05, 0.05]], &s, 0.005);
    assert!(!far.in_contact);
    let deep = contact(&[[0.09, 0.05, 0.05]], &s, 0.005);
    assert!(deep.in_contact && (deep.max_depth_cm - 1.0).abs() < 1e-4);
}

#[test]
fn the_open_hand_penetrates_an_object_it_is_pushed_into() {
    let h = mano::open_hand();
    let ball = sdf::objects::default_set(0).remove(3).mesh; // 3.3 cm ball on z = 0
    let obj = VoxelisedObject::new(&ball, 0.005).unwrap();
    let (c, _) = mano::HandModel::palm_of(&h.rest_joints());
    // Move the hand so that its palm centre sits at the ball's centre: deep overlap.
    let (lo, hi) = ball.bounds().unwrap();
    let bc = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let moved: Vec<[f64; 3]> = h
        .v_template
        .iter()
        .map(|v| [0, 1, 2].map(|k| v[k] - c[k] + bc[k]))
        .collect();
    let far: Vec<[f64; 3]> = h
        .v_template
        .iter()
        .map(|v| [v[0] + 1.0, v[1], v[2]])
        .collect();
    let frames = vec![
        metrics::closed_hand(h, &far),
        metrics::closed_hand(h, &moved),
    ];
    let pv = penetration_volumes(&frames, &obj).unwrap();
    assert_eq!(pv.per_frame_cm3[0], 0.0);
    assert!(pv.gpv_cm3 > 20.0, "{} cm³", pv.gpv_cm3);
}
