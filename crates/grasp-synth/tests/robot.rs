//! Robot-hand grasps (`grasp_synth::robot`) with the bundled LEAP and Allegro hands
//! (skipped when `../shared/data/robot-hands` is absent): what the synthesiser reads from
//! the kinematics, and that every accepted grasp holds what it claims when checked again
//! independently — its depth on the exact SDF of the posed solids' vertices, its thumb
//! contact, its lift test re-run from the recorded reach.

use std::path::Path;

use grasp_synth::robot::RobotSynth;
use robot_hand::RobotHand;
use tpgp_config::Config;

fn hand(file: &str) -> Option<RobotHand> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/robot-hands");
    if !d.is_dir() {
        eprintln!("skipped: {} not found", d.display());
        return None;
    }
    Some(RobotHand::load(&d.join(file)).unwrap())
}

/// The file, its thumb's tip link and its thumb's base (opposition) joint.
const HANDS: [(&str, &str, &str); 2] = [
    ("leap_hand/leap_hand_right.urdf", "thumb_fingertip", "12"),
    (
        "allegro_hand/allegro_hand_right.urdf",
        "link_15.0",
        "joint_12.0",
    ),
];

#[test]
fn the_palm_fingers_and_thumb_are_read_from_the_kinematics() {
    for (file, thumb_tip, thumb_base) in HANDS {
        let Some(h) = hand(file) else { return };
        let s = RobotSynth::new(&h).unwrap();
        let (n, f, _) = s.palm();
        // Both files have the fingers along +z and the palm facing +x (closing moves
        // the fingertips toward +x): within 30° of those axes.
        assert!(n[0] > 0.85, "{file}: palm normal {n:?}");
        assert!(f[2] > 0.85, "{file}: finger direction {f:?}");
        assert!(n.iter().zip(&f).map(|(a, b)| a * b).sum::<f64>().abs() < 1e-12);
        let fingers = s.fingers();
        assert_eq!(fingers.len(), 4, "{file}");
        assert_eq!(fingers[0].0, "thumb");
        let names: Vec<&str> = fingers[0]
            .1
            .iter()
            .map(|&k| h.links[s.rig().source_link(k).unwrap()].name.as_str())
            .collect();
        assert!(names.contains(&thumb_tip), "{file}: the thumb is {names:?}");
        // The thumb's closing joints from the palm out: the first is the one the second
        // closing (thumb base first) closes alone.
        let thumb = &h.fingers().unwrap()[0];
        let joints: Vec<&str> = thumb
            .closing
            .iter()
            .map(|&(d, _)| h.joints[h.dofs[d]].name.as_str())
            .collect();
        assert_eq!(joints.first(), Some(&thumb_base), "{file}: {joints:?}");
        assert!(joints.len() >= 2, "{file}: {joints:?}");
    }
}

#[test]
fn accepted_robot_grasps_hold_when_checked_again() {
    let mut cfg = Config::default();
    cfg.synth.candidates_per_object = 8;
    cfg.synth.top_candidates = 4;
    let can = benchmark::objects::named(0)
        .into_iter()
        .find(|o| o.name == "can")
        .unwrap();
    let ctx = judge::ObjectContext::new(&can.mesh, &can.name, &cfg).unwrap();
    for (file, ..) in HANDS {
        let Some(h) = hand(file) else { return };
        let s = RobotSynth::new(&h).unwrap();
        let r = s.object(&can, &ctx, &cfg).unwrap();
        println!(
            "{file}: {}/{} accepted, rejected {:?}",
            r.accepted.len(),
            r.candidates,
            r.rejected
        );
        assert_eq!(r.candidates, 12);
        assert_eq!(
            r.accepted.len() + r.rejected.values().sum::<usize>(),
            12,
            "{file}: every candidate is accounted for"
        );
        assert!(!r.accepted.is_empty(), "{file}: {:?}", r.rejected);
        for g in &r.accepted {
            assert_eq!(g.pose.len(), h.pose_dim());
            assert_eq!(g.approach.len(), cfg.synth.approach_frames + 1);
            assert_eq!(g.approach.last(), Some(&g.pose));
            for (k, &d) in h.dofs.iter().enumerate() {
                let j = &h.joints[d];
                assert!(g.pose[6 + k] >= j.lower - 1e-12 && g.pose[6 + k] <= j.upper + 1e-12);
            }
            // Depth and contact, again: the posed solids' vertices on the exact SDF
            // (vertices, not the synthesiser's denser samples, so at most as deep).
            let frame = s.rig().frame(&g.pose).unwrap();
            let m = s.rig().posed_mesh(&frame);
            let deepest = -ctx
                .exact
                .distance_many(&m.vertices)
                .into_iter()
                .fold(f64::INFINITY, f64::min);
            assert!(
                deepest * 1e3 <= g.max_depth_mm + 1e-9,
                "{file}: {deepest} vs {g:?}"
            );
            assert!(g.max_depth_mm <= cfg.synth.max_depth * 1e3);
            assert!(g.contacts.iter().any(|c| c == "thumb"), "{file}: {g:?}");
            assert!(
                m.vertices.iter().all(|v| v[2] >= 0.0),
                "{file}: below the table"
            );
            // The lift test from the recorded reach.
            let frames: Vec<sim::HandFrame> = g
                .approach
                .iter()
                .map(|p| s.rig().frame(p).unwrap())
                .collect();
            let lift = sim::lift_test(
                &s.rig().rig,
                &frames,
                ctx.shape().unwrap(),
                cfg.data.fps,
                &cfg.sim,
                false,
            )
            .unwrap();
            assert!(lift.success, "{file}: {lift:?}");
            assert_eq!(lift.height_gain_cm, g.lift_cm);
        }
        // Deterministic: the same draws give the same grasps, bit for bit (the first
        // three side candidates again, alone: draws are made in order).
        let mut few = cfg.clone();
        few.synth.candidates_per_object = 3;
        few.synth.top_candidates = 0;
        let again = s.object(&can, &ctx, &few).unwrap();
        for g in &again.accepted {
            let first = r.accepted.iter().find(|x| x.approach_dir == g.approach_dir);
            assert_eq!(first.map(|x| &x.pose), Some(&g.pose), "{file}");
        }
        assert_eq!(again.candidates, 3);
        assert!(
            !again.accepted.is_empty(),
            "{file}: the check compares something"
        );
    }
}

#[test]
fn a_hand_with_one_finger_is_refused_naming_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("one.urdf");
    let link = |name: &str, size: &str| {
        format!(
            r#"<link name="{name}"><collision><geometry><box size="{size}"/></geometry></collision></link>"#
        )
    };
    let joint = |name: &str, parent: &str, child: &str, z: f64| {
        format!(
            r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/><origin xyz="0 0 {z}"/><axis xyz="0 1 0"/><limit lower="-0.2" upper="1.6" effort="1" velocity="1"/></joint>"#
        )
    };
    let urdf = format!(
        r#"<robot name="one">{}{}{}{}{}</robot>"#,
        link("palm", "0.02 0.08 0.1"),
        link("a", "0.02 0.02 0.04"),
        link("b", "0.02 0.02 0.04"),
        joint("j1", "palm", "a", 0.07),
        joint("j2", "a", "b", 0.04),
    );
    std::fs::write(&p, urdf).unwrap();
    let h = RobotHand::load(&p).unwrap();
    let e = RobotSynth::new(&h).unwrap_err().to_string();
    assert!(
        e.contains("one.urdf") && e.contains("at least two fingers") && e.contains("has 1"),
        "{e}"
    );
}
