//! GOAL's MNet: the object's basis-point offsets against the ball's exact geometry, the
//! end of a reach against hand-computed frames, exact resume and reload, and a trained
//! network's roll-out reaching its training goals.

// The learners' shared test helpers (training data on the fixture's ball, the resume
// rules), from the crate whose training this network goes through.
#[path = "../../refiners/tests/common/mod.rs"]
#[allow(dead_code)]
mod common;
mod reaches;

use motion_nets::goal::{GoalPlanner, Mnet, nearest_offsets};
use reaches::{reach, reach_data, rows};
use refiners::train::{Grasps, TrainData};
use tch::{Kind, Tensor};
use test_fixtures::Ball;
use tpgp_config::{DataConfig, GoalConfig};
use tpgp_opt::TrajectoryPlanner;

fn small() -> GoalConfig {
    GoalConfig {
        vertices: 24,
        basis: 16,
        hidden: 64,
        neurons: 32,
        batch_size: 8,
        perturbations: 4,
        epochs: 3,
        lr: 1e-3,
        dropout: 0.0,
        ..GoalConfig::default()
    }
}

/// The offset of a point outside a ball of centre c and radius R to its surface is
/// (c − p)(1 − R/‖p − c‖); the grid's, from its gradient, agrees within the mesh's
/// facets and the grid's spacing.
#[test]
fn basis_point_offsets_match_the_balls_nearest_points() {
    let b = Ball::default();
    let c = b.case.ball_centre();
    let (lo, hi) = b.case.ball.bounds().unwrap();
    let r = 0.5 * (hi[0] - lo[0]);
    let dirs = [
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.6, 0.0, 0.8],
    ];
    let mut pts = Vec::new();
    let mut want = Vec::new();
    for (k, d) in dirs.iter().enumerate() {
        let dist = r + 0.01 + 0.02 * k as f64;
        let p = [0, 1, 2].map(|i| c[i] + d[i] * dist);
        pts.extend(p);
        want.extend([0, 1, 2].map(|i| (c[i] - p[i]) * (1.0 - r / dist)));
    }
    let pts = Tensor::from_slice(&pts)
        .view([1, 4, 3])
        .to_kind(Kind::Float);
    let got = nearest_offsets(&b.case.field(1), &pts).unwrap();
    let want = Tensor::from_slice(&want)
        .view([1, 4, 3])
        .to_kind(Kind::Float);
    let err = f64::try_from((&got - &want).abs().max()).unwrap();
    assert!(err < 2e-3, "offsets {got:?} vs {want:?}: {err}");
}

/// From the first frame within `reach` of the goal the motion is the straight line to
/// it at the network's own speed (here a steady 1 cm a frame over 10 cm: every
/// frame 1/10 further), held once there, the last frame exactly the goal; the frames
/// before are the roll-out's.
#[test]
fn the_end_of_a_reach_goes_straight_to_the_goal_and_holds() {
    // A network's initial weights come from libtorch's global generator, which a
    // training in another test seeds and draws from.
    let _one = common::one_training();
    let b = Ball::default();
    let cfg = GoalConfig {
        reach: 0.1001,
        ..small()
    };
    let net = Mnet::new(&cfg, b.layer().num_vertices(), tch::Device::Cpu);
    let goal = b.touching;
    // Translation-only frames 1 cm apart along x, from 15 cm away to 1 cm short of it,
    // then 3 frames stalled there.
    let mut frames: Vec<[f64; 51]> = (0..15)
        .map(|k| {
            let mut p = goal;
            p[0] += 0.15 - 0.01 * k as f64;
            p
        })
        .collect();
    let mut near = goal;
    near[0] += 0.01;
    frames.extend([near; 3]);
    let rolled = rows(&frames).unsqueeze(0);
    let g = rows(&[goal]);
    let out = net.end_at_goal(b.layer(), &rolled, &g).unwrap();
    let x: Vec<f64> = Vec::try_from(out.select(2, 0).view([-1]).to_kind(Kind::Double)).unwrap();
    let x0 = goal[0];
    // Frame 5 is the first with every vertex within 10 cm (it is 10 cm away).
    for (k, &xk) in x.iter().enumerate().take(6) {
        assert!(
            (xk - (x0 + 0.15 - 0.01 * k as f64)).abs() < 1e-6,
            "frame {k}: {xk}"
        );
    }
    for (k, &xk) in x.iter().enumerate().skip(6) {
        let want = x0 + (0.10 - 0.01 * (k - 5) as f64).max(0.0);
        assert!((xk - want).abs() < 1e-5, "frame {k}: {xk} vs {want}");
    }
    assert!(
        out.select(1, 17).allclose(&g, 1e-6, 1e-7, false),
        "the last frame is the goal"
    );
}

/// A stalled hand (the network moves it no more) still arrives within one prediction of
/// `future` frames.
#[test]
fn a_stalled_hand_still_arrives_within_one_prediction() {
    // A network's initial weights come from libtorch's global generator, which a
    // training in another test seeds and draws from.
    let _one = common::one_training();
    let b = Ball::default();
    let cfg = small();
    let net = Mnet::new(&cfg, b.layer().num_vertices(), tch::Device::Cpu);
    let goal = b.touching;
    let mut still = goal;
    still[2] += 0.05;
    let rolled = rows(&[still; 20]).unsqueeze(0);
    let g = rows(&[goal]);
    let out = net.end_at_goal(b.layer(), &rolled, &g).unwrap();
    let z: Vec<f64> = Vec::try_from(out.select(2, 2).view([-1]).to_kind(Kind::Double)).unwrap();
    // Frame 0 is within reach: then 1/10 of the 5 cm each frame.
    for (k, &zk) in z.iter().enumerate() {
        let want = goal[2] + 0.05 * (1.0 - (k as f64 / cfg.future as f64).min(1.0));
        assert!((zk - want).abs() < 1e-5, "frame {k}: {zk} vs {want}");
    }
}

/// An untrained MNet predicts a hand that stays still (its heads start at zero).
#[test]
fn an_untrained_network_stays_where_it_is() {
    // A network's initial weights come from libtorch's global generator, which a
    // training in another test seeds and draws from.
    let _one = common::one_training();
    let b = Ball::default();
    let cfg = small();
    tch::manual_seed(1);
    let net = Mnet::new(&cfg, b.layer().num_vertices(), tch::Device::Cpu);
    let start = reach(&b.touching)[0];
    let rolled = net
        .predict_frames(
            b.layer(),
            &b.case.field(1),
            &rows(&[start]),
            &rows(&[b.touching]),
            12,
        )
        .unwrap();
    let s = rows(&[start]).unsqueeze(1).expand([1, 13, 51], false);
    let err = f64::try_from((&rolled - s).abs().max()).unwrap();
    assert!(err < 1e-4, "{err}");
}

/// Resuming after an epoch ends with the uninterrupted run's losses and weights; a
/// config differing only in `reach` resumes, one differing in the network does not; the
/// reloaded checkpoint plans exactly what the trained network does, and a problem turned
/// about the vertical is planned turned; training on data without approaches is
/// refused.
#[test]
fn training_resumes_exactly_and_reloads_with_the_same_plans() {
    let _one = common::one_training();
    let b = Ball::default();
    let field = b.case.field(1);
    let noise = DataConfig::default();
    let data = reach_data(&b, &field, &noise, 6, &[0.4]);
    let dir = tempfile::tempdir().unwrap();
    let cfg = GoalConfig {
        epochs: 3,
        ..small()
    };
    let use_only = GoalConfig {
        reach: 0.05,
        ..cfg.clone()
    };
    let network = GoalConfig {
        hidden: 48,
        ..cfg.clone()
    };
    let (net, side) =
        common::assert_resumes_exactly::<Mnet>(&b, &data, dir.path(), [&cfg, &use_only, &network]);
    assert_eq!(side.format, "tpgp-goal-mnet");
    let (loaded, _) =
        refiners::train::load_learner::<Mnet>(&dir.path().join("a"), b.layer(), "open-hand")
            .unwrap();
    let problems: Vec<[f64; 51]> = data.val.approach.iter().map(|a| a[0]).collect();
    let goals = rows(&data.val.gt);
    let field1 = b.case.field(problems.len());
    let plan = |n: &Mnet| {
        GoalPlanner {
            net: n,
            layer: b.layer(),
            frames: 40,
        }
        .plan_batch(&field1, &rows(&problems), &goals)
        .unwrap()
    };
    let (p1, p2) = (plan(&net), plan(&loaded));
    assert!(
        p1.frames.equal(&p2.frames),
        "the reloaded network plans alike"
    );
    assert_eq!(p1.frames.size(), [1, 41, 51]);
    // In GOAL's frame the plan turns with the problem: the same problem turned about the
    // ball's vertical axis is planned turned (within the grid's own asymmetry).
    let phi = 1.1;
    let turned_plan = GoalPlanner {
        net: &net,
        layer: b.layer(),
        frames: 40,
    }
    .plan_batch(
        &field1,
        &rows(&[b.case.turned(&problems[0], phi)]),
        &rows(&[b.case.turned(&data.val.gt[0], phi)]),
    )
    .unwrap();
    let frames: Vec<f64> = Vec::try_from(p1.frames.view([-1]).to_kind(Kind::Double)).unwrap();
    let turned: Vec<[f64; 51]> = frames
        .chunks(51)
        .map(|f| b.case.turned(&std::array::from_fn(|k| f[k]), phi))
        .collect();
    let v = |p: &Tensor| {
        b.layer()
            .forward_pose(&p.to_kind(Kind::Float))
            .unwrap()
            .vertices
    };
    let gap = f64::try_from(
        (v(&turned_plan.frames.squeeze_dim(0)) - v(&rows(&turned)))
            .abs()
            .max(),
    )
    .unwrap();
    assert!(
        gap < 2e-3,
        "the turned problem's plan is {gap} m off the turned plan"
    );
    let bare = TrainData {
        train: Grasps {
            approach: Vec::new(),
            ..data.train.clone()
        },
        ..reach_data(&b, &field, &noise, 6, &[0.4])
    };
    let e = refiners::train::fit::<Mnet>(
        &common::spec(&cfg, 3, &bare, dir.path().join("c"), None),
        b.layer(),
        |_, _, _, _| {},
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("approaches"), "{e}");
}

/// Trained on two reaches (1600 steps), the network's own roll-out (before the end of
/// the reach takes over) comes to within 40 % of its starting distance from each goal
/// (the untrained one stays where it starts; on this little data it does not learn to
/// stay once there, which the end of the reach provides); its validation error falls to
/// half the first epoch's, below the straight line's that knows when the ground truth
/// arrives.
#[test]
fn a_trained_network_rolls_out_to_its_training_goals() {
    let _one = common::one_training();
    let b = Ball::default();
    let field = b.case.field(1);
    let noise = DataConfig::default();
    let data = reach_data(&b, &field, &noise, 2, &[0.0]);
    let dir = tempfile::tempdir().unwrap();
    let cfg = GoalConfig {
        epochs: 200,
        perturbations: 32,
        ..small()
    };
    let (net, side) = refiners::train::fit::<Mnet>(
        &common::spec(&cfg, 5, &data, dir.path().to_owned(), None),
        b.layer(),
        |_, _, _, _| {},
    )
    .unwrap();
    let first = side.stats[0].val_error;
    let last = side.stats.last().unwrap().val_error;
    assert!(
        last < 0.5 * first && last < side.val_input_error,
        "validation error {first} → {last} mm (the line's {})",
        side.val_input_error
    );
    let starts: Vec<[f64; 51]> = data.train.approach.iter().map(|a| a[0]).collect();
    let goals = rows(&data.train.gt);
    let f = b.case.field(starts.len());
    let rolled = net
        .predict_frames(b.layer(), &f, &rows(&starts), &goals, 40)
        .unwrap();
    let v = |p: &Tensor| b.layer().forward_pose(p).unwrap().vertices;
    let g = v(&goals);
    let away = |p: &Tensor| {
        Vec::<f64>::try_from((v(p) - &g).norm_scalaropt_dim(2, [-1], false).mean_dim(
            &[1i64][..],
            false,
            Kind::Double,
        ))
        .unwrap()
    };
    // The closest the network's own roll-out comes to each goal, over its 40 frames.
    let start = away(&rows(&starts));
    let closest = (1..=40).fold(vec![f64::INFINITY; start.len()], |acc, fr| {
        let d = away(&rolled.select(1, fr));
        acc.iter().zip(&d).map(|(a, b)| a.min(*b)).collect()
    });
    for (s, c) in start.iter().zip(&closest) {
        assert!(
            *s > 0.12 && *c < 0.4 * s,
            "mean vertex distance to the goal {s} → at best {c} m"
        );
    }
}

/// `configs/refiners-full.toml` gives every learned baseline about the optimiser steps it
/// makes at the default size: the full benchmark's 1 072 train grasps (seed 0, as made
/// on an AVX-512 CPU; 1 082 on AVX2) against the default's 239, fewer epochs over more
/// batches.
#[test]
fn the_full_size_config_trains_each_network_for_the_default_sizes_steps() {
    use refiners::train::Learner;
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/refiners-full.toml");
    let full = tpgp_config::Config::from_file(&path).unwrap();
    let d = tpgp_config::Config::default();
    let pairs = [
        (
            refiners::RefineNet::schedule(&d.refinenet),
            refiners::RefineNet::schedule(&full.refinenet),
        ),
        (
            refiners::ContactNet::schedule(&d.grasptta),
            refiners::ContactNet::schedule(&full.grasptta),
        ),
        (
            refiners::DeepContact::schedule(&d.contactopt),
            refiners::DeepContact::schedule(&full.contactopt),
        ),
        (Mnet::schedule(&d.goal), Mnet::schedule(&full.goal)),
        (
            motion_nets::Toch::schedule(&d.toch),
            motion_nets::Toch::schedule(&full.toch),
        ),
    ];
    let got: Vec<[usize; 2]> = pairs
        .iter()
        .map(|&(a, b)| [a.planned_steps(239), b.planned_steps(1072)])
        .collect();
    // RefineNet, ContactNet, DeepContact, MNet, TOCH: default size → full size.
    assert_eq!(
        got,
        [
            [1534, 1608],
            [1534, 1608],
            [956, 1072],
            [2360, 2412],
            [708, 804]
        ]
    );
    for [a, b] in got {
        assert!(b >= a && (b as f64) < 1.15 * a as f64, "{a} → {b} steps");
    }
}
