//! What the learned refiners' tests share: training data on the fixture's ball.

use std::path::PathBuf;

use refiners::train::{Grasps, TrainData, TrainSpec};
use sdf::GridSdf;
use test_fixtures::Ball;
use tpgp_config::DataConfig;

/// libtorch's generator is global to the process: one training at a time.
pub static TRAINING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds [`TRAINING`] for the rest of the test, whatever a panicking test left.
pub fn one_training() -> std::sync::MutexGuard<'static, ()> {
    TRAINING.lock().unwrap_or_else(|e| e.into_inner())
}

/// `n` touching grasps turned round the ball, all on its row 0.
pub fn grasps(b: &Ball, n: usize) -> Grasps {
    Grasps {
        gt: b.turns(n),
        object: vec![0; n],
        approach: Vec::new(),
    }
}

/// Training data on the ball's one-row `field`: `n` grasps, validated on the touching
/// grasp turned by each of `val`.
pub fn ball_data<'a>(
    b: &Ball,
    field: &'a GridSdf,
    noise: &'a DataConfig,
    n: usize,
    val: &[f64],
) -> TrainData<'a> {
    TrainData {
        field,
        train: grasps(b, n),
        val: Grasps {
            gt: val.iter().map(|&phi| b.turned(phi)).collect(),
            object: vec![0; val.len()],
            approach: Vec::new(),
        },
        noise,
        data: "ball".into(),
    }
}

/// A training of `cfg` on `data` into `dir` for the open hand.
pub fn spec<'a, C>(
    cfg: &'a C,
    seed: u64,
    data: &'a TrainData<'a>,
    dir: PathBuf,
    stop_after: Option<usize>,
) -> TrainSpec<'a, C> {
    TrainSpec {
        cfg,
        seed,
        data,
        hand_model: "open-hand".into(),
        out_dir: dir,
        stop_after,
    }
}

/// Turns the networks never saw, each 1 cm into the ball and 1.5 cm above it, `[6, 51]`
/// (sunk, raised, sunk, …).
pub fn sunk_and_raised(b: &Ball) -> tch::Tensor {
    let mut probes = Vec::new();
    for phi in [0.13, 1.7, 4.0] {
        let mut sunk = b.turned(phi);
        sunk[2] -= 0.01;
        let mut raised = b.turned(phi);
        raised[2] += 0.015;
        probes.push(sunk);
        probes.push(raised);
    }
    tch::Tensor::from_slice(probes.as_flattened())
        .view([6, 51])
        .to_kind(tch::Kind::Float)
}

/// A refiner's output for [`sunk_and_raised`]: each sunk grasp's mean depth and each
/// raised one's gap at least halved.
pub fn assert_lifted_and_lowered(b: &Ball, inputs: &tch::Tensor, refined: &tch::Tensor) {
    let before = b.case.contact(inputs);
    let after = b.case.contact(refined);
    for k in 0..3 {
        let (s0, s1) = (before[2 * k], after[2 * k]);
        assert!(s1.0 < 0.5 * s0.0, "sunk grasp {k}: depth {s0:?} → {s1:?}");
        let (r0, r1) = (before[2 * k + 1], after[2 * k + 1]);
        assert!(r1.1 < 0.5 * r0.1, "raised grasp {k}: gap {r0:?} → {r1:?}");
    }
}

/// Trains `cfg` (3 epochs, seed 3) on `data` into `dir/a` whole and into `dir/b` stopped
/// after one epoch and resumed, and checks the resume rules every learner keeps: the
/// sidecar's format and finite validation errors, the resumed run's losses and weights
/// the uninterrupted one's, a config differing only in the network's use (`use_only`)
/// resuming `dir/a`, one differing in the network (`network`) refused. Returns the
/// whole run's network and sidecar.
pub fn assert_resumes_exactly<L: refiners::train::Learner>(
    b: &Ball,
    data: &TrainData<'_>,
    dir: &std::path::Path,
    [cfg, use_only, network]: [&L::Config; 3],
) -> (L, refiners::train::Sidecar<L::Config>) {
    let fit = |c: &L::Config, sub: &str, stop_after| {
        refiners::train::fit::<L>(
            &spec(c, 3, data, dir.join(sub), stop_after),
            b.layer(),
            |_, _, _, _| {},
        )
    };
    let (whole, side) = fit(cfg, "a", None).unwrap();
    assert_eq!((side.epochs_done, side.stats.len()), (3, 3));
    assert_eq!(side.format, L::FORMAT);
    assert!(side.val_input_error > 0.0 && side.stats.iter().all(|s| s.val_error.is_finite()));
    let (_, part) = fit(cfg, "b", Some(1)).unwrap();
    assert_eq!(part.epochs_done, 1);
    let (resumed, side_b) = fit(cfg, "b", None).unwrap();
    assert_eq!(side_b.stats, side.stats);
    for ((n, x), (_, y)) in whole.named_tensors().iter().zip(resumed.named_tensors()) {
        assert!(x.equal(&y), "{n} differs after resuming");
    }
    let (_, again) = fit(use_only, "a", None).unwrap();
    assert_eq!(again.stats, side.stats);
    let e = fit(network, "a", None).err().unwrap();
    assert!(e.to_string().contains("use another --out"), "{e}");
    (whole, side)
}
