//! A robot hand's scores against independent truth (skipped when
//! `../shared/data/robot-hands` is absent): the penetration volume of its overlapping
//! link solids against a count of the object's voxel centres inside any solid by each
//! solid's exact signed distance, and SE of a wrist moving as a cubic in time against
//! its analytic third derivative.

use std::path::Path;

use judge::{ObjectContext, RobotScorer};
use robot_hand::RobotHand;
use tpgp_config::Config;

fn leap() -> Option<RobotHand> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/robot-hands/leap_hand/leap_hand_right.urdf");
    if !p.is_file() {
        eprintln!("skipped: {} not found", p.display());
        return None;
    }
    Some(RobotHand::load(&p).unwrap())
}

/// A pose within the limits: the wrist turned off the lattice's axes, every joint a
/// third of the way from its lower limit.
fn pose(h: &RobotHand, transl: [f64; 3]) -> Vec<f64> {
    let mut q = vec![transl[0], transl[1], transl[2], 0.3, -0.5, 0.7];
    q.extend(h.dofs.iter().map(|&j| {
        let jt = &h.joints[j];
        jt.lower + (jt.upper - jt.lower) / 3.0
    }));
    q
}

#[test]
fn the_volume_of_overlapping_link_solids_counts_each_voxel_once() {
    let Some(h) = leap() else { return };
    let cfg = Config::default();
    let rig = sim::RobotRig::new(&h).unwrap();
    let scorer = RobotScorer::new(&rig, &cfg);
    let q = pose(&h, [0.0; 3]);
    let frame = rig.frame(&q).unwrap();
    let solids = rig.posed_solids(&frame);
    // The object: a box over the lower half (in z) of the posed hand's bounding box, so
    // that it cuts through palm and fingers.
    let (lo, hi) = solids.iter().filter_map(|m| m.bounds()).fold(
        ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
        |(a, b), (l, u)| {
            (
                [0, 1, 2].map(|k| a[k].min(l[k])),
                [0, 1, 2].map(|k| b[k].max(u[k])),
            )
        },
    );
    let mid = 0.5 * (lo[2] + hi[2]);
    let object = mesh::primitives::cuboid(
        [lo[0] - 0.01, lo[1] - 0.01, lo[2] - 0.01],
        [hi[0] + 0.01, hi[1] + 0.01, mid],
    );
    let ctx = ObjectContext::new(&object, "half", &cfg).unwrap();
    let pv = scorer.volumes(&ctx, &[q.clone(), q.clone()]).unwrap();
    // Independently: every voxel centre of the object's lattice inside the box and inside
    // any solid by that solid's exact signed distance.
    let h_vox = cfg.metrics.voxel_size;
    let grid = mesh::voxel::grid_of(&object, h_vox).unwrap();
    let exact: Vec<sdf::ExactSdf> = solids
        .iter()
        .enumerate()
        .map(|(i, m)| sdf::ExactSdf::new(m, &format!("solid {i}")).unwrap())
        .collect();
    let bounds: Vec<([f64; 3], [f64; 3])> = solids.iter().map(|m| m.bounds().unwrap()).collect();
    let (olo, ohi) = object.bounds().unwrap();
    let (mut inside_any, mut inside_sum) = (0usize, 0usize);
    for k in 0..grid.dims[2] {
        for j in 0..grid.dims[1] {
            for i in 0..grid.dims[0] {
                let p = [0, 1, 2].map(|a| {
                    let idx = [i, j, k][a] as i64 + grid.first[a];
                    (idx as f64 + 0.5) * h_vox
                });
                if !(0..3).all(|a| p[a] > olo[a] && p[a] < ohi[a]) {
                    continue;
                }
                let n = exact
                    .iter()
                    .zip(&bounds)
                    .filter(|(_, (l, u))| (0..3).all(|a| p[a] >= l[a] && p[a] <= u[a]))
                    .filter(|(e, _)| e.distance(p) < 0.0)
                    .count();
                inside_any += usize::from(n > 0);
                inside_sum += n;
            }
        }
    }
    let cell = h_vox.powi(3) * 1e6;
    let want = inside_any as f64 * cell;
    assert!(
        inside_any > 100,
        "the box should cut the hand: {inside_any} voxels"
    );
    // The solids do overlap here: summing them would count more.
    assert!(inside_sum > inside_any, "{inside_sum} vs {inside_any}");
    assert!(
        (pv.gpv_cm3 - want).abs() <= 2.0 * cell,
        "GPV {} cm³ against {want} cm³ ({inside_any} voxels; summed {inside_sum})",
        pv.gpv_cm3
    );
    assert_eq!(pv.tpv_cm3, pv.gpv_cm3);
}

#[test]
fn se_of_a_wrist_moving_as_a_cubic_is_its_third_derivative() {
    // x(t) = a t³ along x, the hand otherwise fixed: every joint position has the third
    // derivative 6a, which the third difference gives exactly.
    let Some(h) = leap() else { return };
    let cfg = Config::default();
    let rig = sim::RobotRig::new(&h).unwrap();
    let scorer = RobotScorer::new(&rig, &cfg);
    let a = 0.5;
    let fps = cfg.metrics.fps;
    let poses: Vec<Vec<f64>> = (0..12)
        .map(|k| {
            let t = k as f64 / fps;
            pose(&h, [a * t.powi(3), 0.1, 0.2])
        })
        .collect();
    let (w, wrist) = scorer.jerk(&poses).unwrap();
    assert_eq!(w.len(), 9);
    let want = 6.0 * a * 100.0;
    for x in &w {
        assert!((x - want).abs() < 1e-6 * want, "{x} vs {want}");
    }
    assert!((wrist - want).abs() < 1e-6 * want, "{wrist} vs {want}");
    // Standing still: zero (to rounding: x − 3x + 3x − x need not vanish in floats).
    let still = vec![pose(&h, [0.0; 3]); 6];
    let (w, wrist) = scorer.jerk(&still).unwrap();
    assert!(w.iter().all(|x| *x < 1e-9) && wrist < 1e-9, "{w:?}");
    // Too few frames for SE, and a pose of the wrong size, are errors.
    let ctx =
        ObjectContext::new(&mesh::primitives::cuboid([1.0; 3], [1.1; 3]), "far", &cfg).unwrap();
    let e = scorer.score(&ctx, &still[..3]).unwrap_err().to_string();
    assert!(e.contains("at least 4 frames"), "{e}");
    let e = scorer.jerk(&vec![vec![0.0; 7]; 4]).unwrap_err().to_string();
    assert!(e.contains("a pose has 22 values"), "{e}");
}
