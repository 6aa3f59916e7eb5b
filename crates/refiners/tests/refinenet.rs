//! RefineNet: the posing it refines through against the hand layer, its losses against
//! hand-computed values, exact resume and reload, and what a trained one does to a sunk
//! and a lifted grasp.

use mano::{HandLayer, open_hand};
use refiners::refinenet::{edges, pose_vertices, to_pose, to_rot6d};
use refiners::train::{self, TrainSpec};
use tch::{Device, Kind, Tensor};
mod common;

use test_fixtures::Ball;
use tpgp_config::{DataConfig, RefinenetConfig};
use tpgp_opt::GraspRefiner;
use util::SplitMix;

fn layer(kind: Kind) -> HandLayer {
    HandLayer::new(open_hand(), Device::Cpu, kind, true).unwrap()
}

fn vertices(layer: &HandLayer, p: &Tensor) -> Tensor {
    layer.forward_pose(p).unwrap().vertices
}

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
    let b = Ball::default();
    let (field, noise) = (b.case.field(1), DataConfig::default());
    let data = common::ball_data(&b, &field, &noise, 8, &[0.3, 2.0]);
    let cfg = small();
    let _one = common::one_training();
    let tmp = tempfile::tempdir().unwrap();
    let spec =
        |dir: &str, stop_after| common::spec(&cfg, 3, &data, tmp.path().join(dir), stop_after);
    // RefineNet's config is all network: the same one resumes, another is refused.
    let deeper = RefinenetConfig {
        hidden: 8,
        ..cfg.clone()
    };
    let (whole, side) = common::assert_resumes_exactly::<refiners::RefineNet>(
        &b,
        &data,
        tmp.path(),
        [&cfg, &cfg, &deeper],
    );
    assert!(side.val_input_error > 1.0);
    // Another seed refuses to continue this folder.
    let other = TrainSpec {
        seed: 4,
        ..spec("a", None)
    };
    let e = train::train(&other, b.layer(), |_, _, _, _| {})
        .err()
        .unwrap();
    assert!(e.to_string().contains("use another --out"), "{e}");

    let (loaded, _) = train::load(&tmp.path().join("a"), b.layer(), "open-hand").unwrap();
    let inputs = Tensor::from_slice(&[b.turned(0.5), b.turned(1.5)].concat())
        .view([2, 51])
        .to_kind(Kind::Float);
    let f2 = b.case.field(2);
    let r1 = refiners::Refiner {
        net: &whole,
        layer: b.layer(),
    }
    .refine(&f2, &inputs)
    .unwrap();
    let r2 = refiners::Refiner {
        net: &loaded,
        layer: b.layer(),
    }
    .refine(&f2, &inputs)
    .unwrap();
    assert!(r1.target.equal(&r2.target));
    assert!(
        max_abs(&r1.target, &inputs) > 1e-4,
        "the refiner moved nothing"
    );
    // A checkpoint for another hand is refused by name.
    let e = train::load(&tmp.path().join("a"), b.layer(), "mano")
        .err()
        .unwrap();
    assert!(e.to_string().contains("open-hand"), "{e}");
}

#[test]
fn a_trained_refinenet_lifts_a_sunk_grasp_and_lowers_a_raised_one() {
    let b = Ball::default();
    let (field, noise) = (b.case.field(1), DataConfig::default());
    let data = common::ball_data(&b, &field, &noise, 24, &[]);
    let cfg = RefinenetConfig {
        hidden: 64,
        neurons: 32,
        batch_size: 12,
        perturbations: 8,
        epochs: 1,
        min_steps: 200,
        ..RefinenetConfig::default()
    };
    let _one = common::one_training();
    let tmp = tempfile::tempdir().unwrap();
    let spec = common::spec(&cfg, 0, &data, tmp.path().to_owned(), None);
    let (net, _) = train::train(&spec, b.layer(), |_, _, _, _| {}).unwrap();
    let inputs = common::sunk_and_raised(&b);
    let out = refiners::Refiner {
        net: &net,
        layer: b.layer(),
    }
    .refine(&b.case.field(6), &inputs)
    .unwrap();
    common::assert_lifted_and_lowered(&b, &inputs, &out.target);
}
