//! The physics tests with the open hand: a power grasp of a standing cylinder lifts it
//! and holds it in SD; the same hand 3 cm short of it, or a palm driven through it, fails.

mod common;

use common::{episode, forward, grasp, palm_target, setup};
use mano::open_hand;
use sim::HandRig;
use sim::Outcome;
use tpgp_config::{HandDrive, SimConfig};

#[test]
fn a_power_grasp_lifts_the_cylinder_and_near_misses_fail() {
    // The kinematic hand's grip is penetration: it takes a small squeeze (20° pushes
    // the cylinder out of the fist), the PD hand's is its motors (the default 20°).
    // The cylinder weighs 1 kg here (`lift_density = 0`): at water's density (0.24 kg)
    // the PD fingers closing from 3 cm short still catch it and lift it. The PD hand
    // also with the object's continuous collision detection on (off by default).
    for (hand, squeeze_deg, object_ccd) in [
        (HandDrive::Kinematic, 5.0, false),
        (HandDrive::Pd, 20.0, false),
        (HandDrive::Pd, 20.0, true),
    ] {
        power_grasp_and_near_misses(&SimConfig {
            hand,
            squeeze_deg,
            lift_density: 0.0,
            object_ccd,
            ..SimConfig::default()
        });
    }
}

fn power_grasp_and_near_misses(cfg: &SimConfig) {
    let cfg = cfg.clone();
    let s = setup();
    let palm = palm_target(&s);
    let hp = grasp(&s, palm);
    let good = episode(&s, palm, &hp, &cfg);
    println!("power grasp: {good:?}");
    assert_eq!(good.outcome, Outcome::Success, "{good:?}");
    assert!(good.height_gain_cm >= 15.0);
    assert_eq!(
        episode(&s, palm, &hp, &cfg),
        good,
        "episodes are deterministic"
    );

    // The same grasp 3 cm short of the cylinder: the curled fingertips only brush and
    // tip it, and it is not lifted.
    let short = [palm[0] + 0.03, palm[1], palm[2]];
    let miss = episode(&s, short, &hp, &cfg);
    println!("3 cm short: {miss:?}");
    assert!(!miss.success && miss.height_gain_cm < 5.0, "{miss:?}");
    // Closing fully there (no object to stop the fingers) does not hold it either.
    let fist = episode(&s, short, &grasp(&s, short), &cfg);
    assert!(!fist.success, "{fist:?}");

    // Driving the palm to the cylinder's axis shoves it over.
    let through = [0.0, -0.01, 0.06];
    let hit = episode(&s, through, &[0.0; 45], &cfg);
    println!("palm through: {hit:?}");
    assert_eq!(hit.outcome, Outcome::KnockedOver, "{hit:?}");
    // The timeline: the flat hand's outstretched thumb (joint 14) touches first, on the
    // way in (the palm reaches the axis at 20 of 30 frames), and the cylinder has moved
    // 1 cm after that touch and before the palm stops; the good grasp is touched, and
    // moved, later in its approach.
    let (at, joint) = hit.first_touch.expect("the hand touches");
    assert_eq!(
        mano::Part::of_joint(joint),
        Some(mano::Part::Finger(mano::Finger::Thumb))
    );
    assert!(at > 0.0 && at < 20.0 / 30.0, "{hit:?}");
    let moved = hit.moved_at.expect("the cylinder is shoved");
    assert!(moved >= at && moved <= 20.0 / 30.0 + 1e-9, "{hit:?}");
    let (good_at, _) = good.first_touch.expect("the grasp touches before closing");
    assert!(good_at > at + 0.1, "{good:?} vs {hit:?}");
    assert!(
        good.moved_at.is_none_or(|m| m > moved + 0.1),
        "{good:?} vs {hit:?}"
    );
}

#[test]
fn the_power_grasp_holds_the_cylinder_in_sd_and_a_hand_3_cm_away_does_not() {
    let s = setup();
    let cfg = SimConfig::default();
    let palm = palm_target(&s);
    let hp = grasp(&s, palm);
    let h = mano::open_hand();
    let obj = common::cylinder();
    let (v, _) = forward(&s, palm, &hp);
    let held = sim::simulation_displacement(&sim::hand_link_hulls(h, &v), &obj, &cfg).unwrap();
    println!("power grasp SD: {held:?}");
    assert!(held.sd_cm < 2.0 && held.sd_hold_cm < 2.0, "{held:?}");
    let away = [palm[0] + 0.03, palm[1], palm[2]];
    let (v, _) = forward(&s, away, &[0.0; 45]);
    let fell = sim::simulation_displacement(&sim::hand_link_hulls(h, &v), &obj, &cfg).unwrap();
    println!("open hand 3 cm away SD: {fell:?}");
    assert!(fell.sd_cm > 10.0, "free fall: {fell:?}");
}

fn angle_deg(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> f64 {
    let tr: f64 = (0..3)
        .map(|i| (0..3).map(|k| a[i][k] * b[i][k]).sum::<f64>())
        .sum();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn pd_fingers_follow_the_plan_in_free_space_and_stop_on_the_object() {
    let s = setup();
    let cfg = SimConfig {
        hand: HandDrive::Pd,
        ..SimConfig::default()
    };
    let palm = palm_target(&s);
    let hp = grasp(&s, palm);
    // States are recorded once per trajectory frame from the start of the settle phase;
    // this one is the last approach frame (the target pose).
    let last = (cfg.settle_s * 30.0).round() as usize + 30;
    let worst = |palm: [f64; 3]| {
        let r = common::episode_recorded(&s, palm, &hp, &cfg, true);
        let (_, target) = forward(&s, palm, &hp);
        let st = &r.states[last];
        assert_eq!(st.links.len(), 16);
        st.links[1..]
            .iter()
            .map(|(j, l)| angle_deg(l.rotation, target[*j].rotation))
            .fold(0.0, f64::max)
    };
    // Half a metre from the cylinder the fingers close freely: within 3° of the plan
    // (they closed through more than 100° in the last third of a second).
    let free = worst([palm[0] + 0.5, palm[1], palm[2]]);
    assert!(free < 3.0, "free-space tracking error {free:.1}°");
    // On the cylinder the plan presses 2 mm into it: the object stops the fingers, a few
    // degrees short of the plan, instead of the fingers passing into it.
    let held = worst(palm);
    assert!(held > 1.0 && held < 15.0, "on the object {held:.1}°");
}

#[test]
fn the_squeeze_flexes_every_finger_joint_about_its_axis_as_the_hand_layer_does() {
    // Independent truth: the hand layer posed at θ'_j = log(R(θ_j) · R(Δ·a_j)), i.e. each
    // joint's own rotation followed by Δ more flexion about its rest flexion axis
    // (agreement to 1e-6: the axis-angle round trip, not the squeeze, limits it).
    let s = setup();
    let h = open_hand();
    let rig = HandRig::new(h);
    let palm = palm_target(&s);
    let hp = grasp(&s, palm);
    let delta = 12f64.to_radians();
    let frames = h.rest_frames();
    let mut tight = hp;
    for j in 0..15 {
        let a = frames[j].flexion_axis;
        let r = mano::rotation_matrix([hp[3 * j], hp[3 * j + 1], hp[3 * j + 2]]);
        let q = mano::rotation_matrix(a.map(|x| x * delta));
        let rq = [0, 1, 2].map(|i| [0, 1, 2].map(|k| (0..3).map(|m| r[i][m] * q[m][k]).sum()));
        tight[3 * j..3 * j + 3].copy_from_slice(&mano::axis_angle(rq));
    }
    let (_, target) = forward(&s, palm, &hp);
    let (_, want) = forward(&s, palm, &tight);
    let got = sim::squeeze(&rig, &target, delta);
    for j in 0..mano::NUM_JOINTS {
        for r in 0..3 {
            assert!(
                (got[j].translation[r] - want[j].translation[r]).abs() < 1e-7,
                "joint {j}"
            );
            for c in 0..3 {
                assert!(
                    (got[j].rotation[r][c] - want[j].rotation[r][c]).abs() < 1e-6,
                    "joint {j}"
                );
            }
        }
    }
    assert_eq!(got[0], target[0], "the wrist does not move");
    let same = sim::squeeze(&rig, &target, 0.0);
    for j in 0..mano::NUM_JOINTS {
        for r in 0..3 {
            assert!((same[j].translation[r] - target[j].translation[r]).abs() < 1e-7);
        }
    }
}
