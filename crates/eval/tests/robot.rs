//! Robot-hand problems (`eval::robot::problem`) follow the human benchmark's rules
//! (skipped when `../shared/data/robot-hands` is absent): the start's palm at the drawn
//! distance out along the approach, its wrist turned within the drawn range, its fingers
//! open; the target within the joint limits and near the grasp.

use std::path::Path;

use mesh::vec3::{add, dist, dot, mat_vec, sub};
use robot_hand::RobotHand;
use tpgp_config::Config;

fn angle_between(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> f64 {
    let tr: f64 = (0..3)
        .map(|i| (0..3).map(|k| a[k][i] * b[k][i]).sum::<f64>())
        .sum();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn robot_problems_start_out_along_the_approach_and_aim_near_the_grasp() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/robot-hands/allegro_hand/allegro_hand_right.urdf");
    if !p.is_file() {
        eprintln!("skipped: {} not found", p.display());
        return;
    }
    let h = RobotHand::load(&p).unwrap();
    let palm = h.palm().unwrap();
    let cfg = Config::default();
    let mut grasp = vec![0.01, 0.02, 0.1, 0.4, -0.3, 1.2];
    grasp.extend(h.mid_pose());
    let dir = [0.6, 0.0, 0.8];
    let rot = mano::rotation_matrix([grasp[3], grasp[4], grasp[5]]);
    let centre = add(mat_vec(&rot, palm.centre), [grasp[0], grasp[1], grasp[2]]);
    let mut rng = util::SplitMix(3);
    for _ in 0..50 {
        let (s, t) = eval::robot::problem(&h, &palm, &grasp, dir, &cfg, &mut rng).unwrap();
        assert_eq!((s.len(), t.len()), (22, 22));
        let rs = mano::rotation_matrix([s[3], s[4], s[5]]);
        let cs = add(mat_vec(&rs, palm.centre), [s[0], s[1], s[2]]);
        let d = dist(cs, centre);
        let [lo, hi] = cfg.data.start_distance;
        assert!(d >= lo - 1e-9 && d <= hi + 1e-9, "start distance {d}");
        let along = dot(sub(cs, centre), [0.6, 0.0, 0.8]);
        assert!((along - d).abs() < 1e-9, "out along the approach");
        let a = angle_between(rs, rot);
        let [alo, ahi] = cfg.data.start_rotation_deg;
        assert!(a >= alo - 1e-6 && a <= ahi + 1e-6, "start turned {a}°");
        assert_eq!(&s[6..], h.open_pose().as_slice());
        let rt = mano::rotation_matrix([t[3], t[4], t[5]]);
        let ct = add(mat_vec(&rt, palm.centre), [t[0], t[1], t[2]]);
        assert!(dist(ct, centre) < 6.0 * cfg.data.noise_transl * 3f64.sqrt());
        for (k, &j) in h.dofs.iter().enumerate() {
            let jt = &h.joints[j];
            assert!(t[6 + k] >= jt.lower && t[6 + k] <= jt.upper);
        }
    }
}
