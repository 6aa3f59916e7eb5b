//! RefineNet: the posing it refines through against the hand layer, its losses against
//! hand-computed values, exact resume and reload, and what a trained one does to a sunk
//! and a lifted grasp.

use mano::{HandLayer, open_hand};
use refiners::refinenet::{edges, pose_vertices, to_pose, to_rot6d};
use refiners::train::{self, Grasps, TrainData, TrainSpec};
use sdf::GridSdf;
use sdf::grid::GridData;
use tch::{Device, Kind, Tensor};
use tpgp_config::{DataConfig, RefinenetConfig};
use tpgp_opt::GraspRefiner;
use util::SplitMix;

fn layer(kind: Kind) -> HandLayer {
    HandLayer::new(open_hand(), Device::Cpu, kind, true).unwrap()
}

fn vertices(layer: &HandLayer, p: &Tensor) -> Tensor {
    layer.forward_pose(p).unwrap().vertices
}

/// libtorch's generator (dropout) is global to the process: one training at a time.
static TRAINING: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn max_abs(a: &Tensor, b: &Tensor) -> f64 {
    f64::try_from((a - b).abs().max()).unwrap()
}

#[test]
fn posing_from_rotation_matrices_matches_the_hand_layer_and_round_trips() {
    let l = layer(Kind::Double);
    let mut rng = SplitMix(7);
    let rows: Vec<f64> = (0..6)
        .flat_map(|i| {
            let mut p = [0.0; 51];
            for (k, x) in p.iter_mut().enumerate() {
                *x = match k {
                    0..3 => 0.1 * rng.gaussian(),
                    3..6 => 0.0,
                    _ => 0.3 * rng.gaussian(),
                };
            }
            // Global rotations from 0.2 to 3.0 rad (up to within 0.14 rad of a half turn).
            let axis = mesh::vec3::normalize([rng.gaussian(), rng.gaussian(), rng.gaussian()]);
            let angle = 0.2 + 0.56 * i as f64;
            p[3..6].copy_from_slice(&axis.map(|a| a * angle));
            p
        })
        .collect();
    let p = Tensor::from_slice(&rows).view([6, 51]);
    let r6 = to_rot6d(&p);
    let ours = pose_vertices(&l, &r6, &p.narrow(1, 0, 3)).unwrap();
    let theirs = vertices(&l, &p);
    // rodrigues' 1e-8 guard on the angle bounds the agreement.
    assert!(
        max_abs(&ours, &theirs) < 1e-8,
        "{}",
        max_abs(&ours, &theirs)
    );
    let back = to_pose(&r6, &p.narrow(1, 0, 3)).unwrap();
    // Back to axis-angles: a global turn of 3 rad divides by sin θ ≈ 0.14.
    assert!(max_abs(&back, &p) < 2e-6, "{}", max_abs(&back, &p));
}

#[test]
fn the_three_losses_match_hand_computed_values() {
    // Three vertices, two edges (0–1, 1–2).
    let v = [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.02, 0.0]];
    let g = [[0.001, 0.0, 0.0], [0.01, 0.002, 0.0], [0.0, 0.02, -0.003]];
    let (d, dg): ([f64; 3], [f64; 3]) = ([0.004, -0.002, 0.01], [0.001, 0.0, -0.006]);
    let w: [f64; 3] = [1.0, 4.0, 10.0];
    let t = |x: &[[f64; 3]; 3]| Tensor::from_slice(x.as_flattened()).view([1, 3, 3]);
    let cfg = RefinenetConfig::default();
    let e = Tensor::from_slice(&[0i64, 1, 1, 2]).view([2, 2]);
    let [ld, lv, le] = train::losses(
        &t(&v),
        &t(&g),
        &Tensor::from_slice(&d).view([1, 3]),
        &Tensor::from_slice(&dg).view([1, 3]),
        &Tensor::from_slice(&w),
        &e,
        &cfg,
    );
    let dist: f64 = (0..3)
        .map(|i| (d[i].abs() - dg[i].abs()).abs() * w[i].powf(0.4))
        .sum::<f64>()
        / 3.0
        * 35.0;
    let vert: f64 = (0..3)
        .flat_map(|i| (0..3).map(move |k| (v[i][k] - g[i][k]).abs() * w[i]))
        .sum::<f64>()
        / 9.0
        * 20.0;
    let edge: f64 = [(0, 1), (1, 2)]
        .iter()
        .flat_map(|&(a, b)| (0..3).map(move |k| ((v[a][k] - v[b][k]) - (g[a][k] - g[b][k])).abs()))
        .sum::<f64>()
        / 6.0
        * 10.0;
    for (got, want) in [(ld, dist), (lv, vert), (le, edge)] {
        let got = f64::try_from(got).unwrap();
        assert!(
            (got - want).abs() < 1e-12 * want.max(1.0),
            "{got} vs {want}"
        );
    }
    // The mesh's edges: each once, from the faces.
    let faces = Tensor::from_slice(&[0i64, 1, 2, 2, 1, 3]).view([2, 3]);
    let got: Vec<i64> = Vec::try_from(edges(&faces).unwrap().view([-1])).unwrap();
    assert_eq!(got, vec![0, 1, 0, 2, 1, 2, 1, 3, 2, 3]);
}

/// The fixture's ball, its grid and hand, and its palm-down pose touching the ball.
struct Ball {
    case: test_fixtures::Case,
    grid: GridData,
    layer: HandLayer,
    touching: [f64; 51],
}

fn ball() -> Ball {
    let case = test_fixtures::case();
    let touching = case.touching();
    Ball {
        grid: case.grid.clone(),
        layer: HandLayer::new(open_hand(), Device::Cpu, Kind::Float, true).unwrap(),
        touching,
        case,
    }
}

impl Ball {
    fn turned(&self, phi: f64) -> [f64; 51] {
        self.case.turned(&self.touching, phi)
    }

    fn field(&self, rows: usize) -> GridSdf {
        let refs: Vec<&GridData> = (0..rows).map(|_| &self.grid).collect();
        GridSdf::new(&refs, Device::Cpu, Kind::Float).unwrap()
    }

    /// (mean depth of the vertices inside the ball, closest vertex's distance), metres.
    fn contact(&self, p: &Tensor) -> Vec<(f64, f64)> {
        let v = vertices(&self.layer, &p.to_kind(Kind::Float));
        let n = p.size()[0];
        let d = self.field(n as usize).lookup(&v).unwrap();
        (0..n)
            .map(|i| {
                let row = d.get(i);
                (
                    f64::try_from((-&row).clamp_min(0.0).mean(Kind::Double)).unwrap(),
                    f64::try_from(row.min()).unwrap(),
                )
            })
            .collect()
    }
}

fn grasps(b: &Ball, n: usize) -> Grasps {
    Grasps {
        gt: (0..n)
            .map(|k| b.turned(std::f64::consts::TAU * k as f64 / n as f64))
            .collect(),
        object: vec![0; n],
    }
}

fn small() -> RefinenetConfig {
    RefinenetConfig {
        hidden: 16,
        neurons: 8,
        iters: 2,
        batch_size: 4,
        perturbations: 1,
        epochs: 3,
        min_steps: 0,
        ..RefinenetConfig::default()
    }
}

#[test]
fn training_resumes_exactly_and_a_reloaded_checkpoint_refines_the_same() {
    let b = ball();
    let field = b.field(1);
    let noise = DataConfig::default();
    let data = TrainData {
        field: &field,
        train: grasps(&b, 8),
        val: Grasps {
            gt: vec![b.turned(0.3), b.turned(2.0)],
            object: vec![0, 0],
        },
        noise: &noise,
        data: "ball".into(),
    };
    let cfg = small();
    let _one = TRAINING.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let spec = |dir: &str, stop_after| TrainSpec {
        cfg: &cfg,
        seed: 3,
        data: &data,
        hand_model: "open-hand".into(),
        out_dir: tmp.path().join(dir),
        stop_after,
    };
    let (whole, side) = train::train(&spec("a", None), &b.layer, |_, _, _, _| {}).unwrap();
    assert_eq!((side.epochs_done, side.stats.len()), (3, 3));
    assert!(
        side.val_input_vertex_mm > 1.0 && side.stats.iter().all(|s| s.val_vertex_mm.is_finite())
    );
    let (_, part) = train::train(&spec("b", Some(1)), &b.layer, |_, _, _, _| {}).unwrap();
    assert_eq!(part.epochs_done, 1);
    let (resumed, side_b) = train::train(&spec("b", None), &b.layer, |_, _, _, _| {}).unwrap();
    assert_eq!(side_b.stats, side.stats);
    for ((n, x), (_, y)) in whole.named_tensors().iter().zip(resumed.named_tensors()) {
        assert!(x.equal(&y), "{n} differs after resuming");
    }
    // Another seed refuses to continue this folder.
    let other = TrainSpec {
        seed: 4,
        ..spec("a", None)
    };
    let e = train::train(&other, &b.layer, |_, _, _, _| {})
        .err()
        .unwrap();
    assert!(e.to_string().contains("use another --out"), "{e}");

    let (loaded, _) = train::load(&tmp.path().join("a"), &b.layer, "open-hand").unwrap();
    let inputs = Tensor::from_slice(&[b.turned(0.5), b.turned(1.5)].concat())
        .view([2, 51])
        .to_kind(Kind::Float);
    let f2 = b.field(2);
    let r1 = refiners::Refiner {
        net: &whole,
        layer: &b.layer,
    }
    .refine(&f2, &inputs)
    .unwrap();
    let r2 = refiners::Refiner {
        net: &loaded,
        layer: &b.layer,
    }
    .refine(&f2, &inputs)
    .unwrap();
    assert!(r1.target.equal(&r2.target));
    assert!(
        max_abs(&r1.target, &inputs) > 1e-4,
        "the refiner moved nothing"
    );
    // A checkpoint for another hand is refused by name.
    let e = train::load(&tmp.path().join("a"), &b.layer, "mano")
        .err()
        .unwrap();
    assert!(e.to_string().contains("open-hand"), "{e}");
}

#[test]
fn a_trained_refinenet_lifts_a_sunk_grasp_and_lowers_a_raised_one() {
    let b = ball();
    let field = b.field(1);
    let noise = DataConfig::default();
    let data = TrainData {
        field: &field,
        train: grasps(&b, 24),
        val: Grasps::default(),
        noise: &noise,
        data: "ball".into(),
    };
    let cfg = RefinenetConfig {
        hidden: 64,
        neurons: 32,
        batch_size: 12,
        perturbations: 8,
        epochs: 1,
        min_steps: 200,
        ..RefinenetConfig::default()
    };
    let _one = TRAINING.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let spec = TrainSpec {
        cfg: &cfg,
        seed: 0,
        data: &data,
        hand_model: "open-hand".into(),
        out_dir: tmp.path().to_owned(),
        stop_after: None,
    };
    let (net, _) = train::train(&spec, &b.layer, |_, _, _, _| {}).unwrap();
    // Turns the network never saw, 1 cm into the ball and 1.5 cm above it.
    let mut probes = Vec::new();
    for phi in [0.13, 1.7, 4.0] {
        let mut sunk = b.turned(phi);
        sunk[2] -= 0.01;
        let mut raised = b.turned(phi);
        raised[2] += 0.015;
        probes.push(sunk);
        probes.push(raised);
    }
    let inputs = Tensor::from_slice(probes.as_flattened())
        .view([6, 51])
        .to_kind(Kind::Float);
    let out = refiners::Refiner {
        net: &net,
        layer: &b.layer,
    }
    .refine(&b.field(6), &inputs)
    .unwrap();
    let before = b.contact(&inputs);
    let after = b.contact(&out.target);
    for k in 0..3 {
        let (s0, s1) = (before[2 * k], after[2 * k]);
        assert!(
            s1.0 < 0.5 * s0.0,
            "sunk grasp {k}: depth {:?} → {:?}",
            s0,
            s1
        );
        let (r0, r1) = (before[2 * k + 1], after[2 * k + 1]);
        assert!(
            r1.1 < 0.5 * r0.1,
            "raised grasp {k}: gap {:?} → {:?}",
            r0,
            r1
        );
    }
}
