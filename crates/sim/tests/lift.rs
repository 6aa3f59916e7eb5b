//! The physics tests with the open hand: a power grasp of a standing cylinder lifts it
//! and holds it in SD; the same hand 3 cm short of it, or a palm driven through it, fails.

mod common;

use common::{episode, forward, grasp, palm_target, setup};
use sim::Outcome;
use tpgp_config::SimConfig;

#[test]
fn a_power_grasp_lifts_the_cylinder_and_near_misses_fail() {
    let s = setup();
    let cfg = SimConfig::default();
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
