//! ContactOpt: the capsule contact model, its losses and DeepContact's features against
//! hand-computed values and finite differences, exact resume and reload of
//! DeepContact's training, and what the optimisation does to a sunk and a raised grasp.

use refiners::contactopt::{
    self, ContactOpt, DeepContact, capsule_contact, class_to_val, contact_loss, contact_maps,
    features, penetration, surface_normals, val_to_class,
};
use refiners::grasptta::object_points;
use refiners::train;
use tch::{Kind, Tensor};
mod common;

use test_fixtures::Ball;
use tpgp_config::{ContactoptConfig, DataConfig};
use tpgp_opt::GraspRefiner;

fn t3(x: &[[f64; 3]]) -> Tensor {
    Tensor::from_slice(x.as_flattened()).view([1, x.len() as i64, 3])
}

fn values(t: &Tensor) -> Vec<f64> {
    Vec::try_from(t.reshape([-1]).to_kind(Kind::Double)).unwrap()
}

#[test]
fn the_contact_model_and_losses_match_hand_computed_values() {
    // A capsule on the origin with normal +z: its axis runs from z = 0.5 mm to −1 mm.
    let c = t3(&[[0.0, 0.0, 0.0]; 4]);
    let n = t3(&[[0.0, 0.0, 1.0]; 4]);
    // 2 mm above the top; 3 mm beside the axis; inside the capsule; 2 mm below the bottom.
    let q = t3(&[
        [0.0, 0.0, 0.0025],
        [0.003, 0.0, -0.0005],
        [0.0005, 0.0, 0.0],
        [0.0, 0.0, -0.003],
    ]);
    let got = values(&capsule_contact(&q, &c, &n));
    let want = [1.0 / 2.0001, 1.0 / 3.0001, 1.0, 1.0 / 2.0001];
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-9, "{got:?} vs {want:?}");
    }

    // Maps: two object points (normals +z, +x) and two hand vertices. Point 0's nearest
    // vertex is 0 (3 mm above it); point 1's nearest is vertex 1 (2 mm out along +x,
    // 1.5 mm beyond its capsule's top). Vertex 1's nearest point is 1, vertex 0's is 0.
    let o = t3(&[[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]);
    let n_o = t3(&[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]);
    let v = t3(&[[0.0, 0.0, 0.003], [0.052, 0.0, 0.0]]);
    let (obj, hand) = contact_maps(&v, &o, &n_o).unwrap();
    let (s0, s1) = (2.5, 1.5);
    for (got, want) in [
        (values(&obj), [1.0 / (s0 + 1e-4), 1.0 / (s1 + 1e-4)]),
        (values(&hand), [1.0 / (s0 + 1e-4), 1.0 / (s1 + 1e-4)]),
    ] {
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-9, "{got:?} vs {want:?}");
        }
    }

    // Missing contact (target 1, current 0.5) costs 3 × 0.5; extra contact 0.25 costs
    // 0.25: mean 0.875.
    let l = contact_loss(
        &Tensor::from_slice(&[1.0, 0.0]).view([1, 2]),
        &Tensor::from_slice(&[0.5, 0.25]).view([1, 2]),
        2.0,
    );
    assert!((values(&l)[0] - 0.875).abs() < 1e-12);
    // Only the vertex deeper than 2 mm counts: (5 − 2) mm / 3 vertices.
    let p = penetration(&Tensor::from_slice(&[-0.005, -0.001, 0.01]).view([1, 3]));
    assert!((values(&p)[0] - 0.001).abs() < 1e-12);
    // ContactOpt's bins: floor(10 c) clamped to 0..=9; a bin's value is its centre.
    let bins: Vec<i64> = Vec::try_from(val_to_class(&Tensor::from_slice(&[
        0.0, 0.05, 0.1, 0.99, 1.0,
    ])))
    .unwrap();
    assert_eq!(bins, [0, 0, 1, 9, 9]);
    let scores = Tensor::eye(10, (Kind::Double, tch::Device::Cpu)).narrow(0, 3, 1);
    assert!((values(&class_to_val(&scores))[0] - 0.35).abs() < 1e-12);
}

#[test]
fn the_contact_maps_gradient_matches_finite_differences() {
    // Hand vertices a few millimetres from a patch of object points, off every axis and
    // outside every capsule (where the clamps are flat).
    let o = t3(&[[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.001]]);
    let n_o = t3(&[[0.0, 0.0, 1.0], [0.0, 0.6, 0.8], [0.0, 0.0, 1.0]]);
    let v0 = [
        [0.001, 0.002, 0.004],
        [0.012, 0.003, 0.005],
        [-0.002, 0.011, 0.006],
    ];
    let w = Tensor::from_slice(&[0.3, -0.7, 1.1, 0.5, 0.9, -0.2]).view([1, 6]);
    let f = |v: &Tensor| {
        let (a, b) = contact_maps(v, &o, &n_o).unwrap();
        (Tensor::cat(&[a, b], 1) * &w).sum(Kind::Double)
    };
    let v = t3(&v0).set_requires_grad(true);
    f(&v).backward();
    let g = values(&v.grad());
    let h = 1e-7;
    for i in 0..9 {
        let mut plus = v0;
        plus[i / 3][i % 3] += h;
        let mut minus = v0;
        minus[i / 3][i % 3] -= h;
        let fd = (f64::try_from(f(&t3(&plus))).unwrap() - f64::try_from(f(&t3(&minus))).unwrap())
            / (2.0 * h);
        assert!(
            (g[i] - fd).abs() < 1e-5 * fd.abs().max(1.0),
            "{i}: {} vs {fd}",
            g[i]
        );
    }
}

#[test]
fn features_and_normals_match_hand_computed_values() {
    // Two hand vertices (normals +z, +x) and two object points (normals +y, −z).
    let v = t3(&[[0.0, 0.0, 0.0], [0.02, 0.0, 0.0]]);
    let n_v = t3(&[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]);
    let o = t3(&[[0.0, 0.0, 0.01], [0.03, 0.0, 0.0]]);
    let n_o = t3(&[[0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]);
    let mut kp = [[0.0; 3]; 21];
    kp[1] = [0.0, 0.0, 0.02];
    let (fh, fo) = features(&v, &n_v, &t3(&kp), &o, &n_o).unwrap();
    assert_eq!(fh.size(), [1, 2, 25]);
    let (fh, fo) = (values(&fh), values(&fo));
    // Vertex 0: flag 1; (v − object centroid (0.015, 0, 0.005)) · n = −0.005; its nearest
    // point is 0, 1 cm away along its normal; 0 and 2 cm from keypoints 0 and 1.
    assert_eq!(&fh[..4], &[1.0, -0.005, 0.01, 0.01]);
    assert!((fh[4] - 0.0).abs() < 1e-12 && (fh[5] - 0.02).abs() < 1e-12);
    // Vertex 1: its nearest point is 1, 1 cm along its normal +x.
    assert!((fh[25 + 2] - 0.01).abs() < 1e-12 && (fh[25 + 3] - 0.01).abs() < 1e-12);
    // Point 1: flag 0; (o − hand centroid (0.01, 0, 0)) · (0, 0, −1) = 0; nearest vertex 1
    // 1 cm away, perpendicular to its normal.
    for (g, w) in fo[25..29].iter().zip([0.0, 0.0, 0.01, 0.0]) {
        assert!((g - w).abs() < 1e-12, "{fo:?}");
    }

    // The ball's normals point away from its centre.
    let b = Ball::default();
    let f = b.case.field(1);
    let pts = object_points(&f, 64, Kind::Float).unwrap();
    let normals = surface_normals(&f, &pts).unwrap();
    let c = b.case.ball_centre();
    let centre = Tensor::from_slice(&c).to_kind(Kind::Float).view([1, 1, 3]);
    let radial = &pts - centre;
    let radial = &radial / radial.norm_scalaropt_dim(2, [-1], true);
    let worst = f64::try_from(
        (normals * radial)
            .sum_dim_intlist(&[-1i64][..], false, Kind::Float)
            .min(),
    )
    .unwrap();
    assert!(worst > 0.99, "{worst}");
}

fn small() -> ContactoptConfig {
    ContactoptConfig {
        points: 128,
        width: 8,
        neighbours: 8,
        batch_size: 4,
        perturbations: 1,
        epochs: 3,
        min_steps: 0,
        opt_iters: 20,
        restarts: 2,
        ..ContactoptConfig::default()
    }
}

#[test]
fn deepcontact_resumes_exactly_and_a_reloaded_one_optimises_the_same() {
    let b = Ball::default();
    let (field, noise) = (b.case.field(1), DataConfig::default());
    let data = common::ball_data(&b, &field, &noise, 8, &[0.3, 2.0]);
    let cfg = small();
    let _one = common::one_training();
    let tmp = tempfile::tempdir().unwrap();
    // The optimisation's settings do not change the network; a network setting does.
    let other = ContactoptConfig {
        opt_iters: 5,
        restarts: 3,
        ..cfg.clone()
    };
    let wider = ContactoptConfig {
        width: 16,
        ..cfg.clone()
    };
    let (mut whole, _) = common::assert_resumes_exactly::<DeepContact>(
        &b,
        &data,
        tmp.path(),
        [&cfg, &other, &wider],
    );
    // The pose basis was fit: 15 orthonormal rows (the 8 grasps span at most 7).
    let pca = &whole.pca;
    let gram = pca.matmul(&pca.transpose(0, 1)).to_kind(Kind::Double);
    let diag = values(&gram.diagonal(0, 0, 1));
    assert!(diag[..7].iter().all(|d| (d - 1.0).abs() < 1e-4), "{diag:?}");
    let (loaded, _) =
        train::load_learner::<DeepContact>(&tmp.path().join("a"), b.layer(), "open-hand").unwrap();
    assert!(loaded.pca.equal(&whole.pca));
    let inputs = Tensor::from_slice(&[b.turned(0.5), b.turned(1.5)].concat())
        .view([2, 51])
        .to_kind(Kind::Float);
    let f2 = b.case.field(2);
    let run = |net: &DeepContact, cfg: &ContactoptConfig| {
        ContactOpt {
            net,
            layer: b.layer(),
            cfg,
            seed: 7,
        }
        .refine(&f2, &inputs)
        .unwrap()
    };
    whole.vs.freeze();
    let (r1, r2) = (run(&whole, &cfg), run(&loaded, &cfg));
    assert!(r1.target.equal(&r2.target));
    let moved = f64::try_from((&r1.target - &inputs).abs().max()).unwrap();
    assert!(moved > 1e-4, "the optimisation moved nothing");
    // A step far too large: the rows that fly off are failures, with their input back.
    let wild = ContactoptConfig {
        opt_lr: 50.0,
        ..cfg.clone()
    };
    let r = run(&loaded, &wild);
    for (i, st) in r.status.iter().enumerate() {
        let tpgp_opt::Status::Failed(why) = st else {
            panic!("row {i}: {st:?}");
        };
        assert!(why.contains("diverged"), "{why}");
        assert!(r.target.get(i as i64).equal(&inputs.get(i as i64)));
    }
    // A row that is not finite fails alone; the other is refined as before.
    let mut bad = [b.turned(0.5), b.turned(1.5)];
    bad[0][7] = f64::NAN;
    let bad = Tensor::from_slice(bad.as_flattened())
        .view([2, 51])
        .to_kind(Kind::Float);
    let r = ContactOpt {
        net: &loaded,
        layer: b.layer(),
        cfg: &cfg,
        seed: 7,
    }
    .refine(&f2, &bad)
    .unwrap();
    assert!(
        matches!(r.status[0], tpgp_opt::Status::Failed(_)),
        "{:?}",
        r.status
    );
    assert!(matches!(r.status[1], tpgp_opt::Status::MaxIterations));
    assert!(
        r.target
            .get(1)
            .allclose(&r2.target.get(1), 1e-4, 1e-5, false)
    );
    let e = train::load_learner::<DeepContact>(&tmp.path().join("a"), b.layer(), "mano")
        .err()
        .unwrap();
    assert!(e.to_string().contains("open-hand"), "{e}");
    // Another learner's folder is refused by its sidecar's name.
    assert!(
        train::load_learner::<refiners::ContactNet>(&tmp.path().join("a"), b.layer(), "open-hand")
            .is_err()
    );
    let _ = contactopt::BINS;
}

#[test]
fn a_trained_deepcontact_gives_a_target_the_optimisation_approaches() {
    let b = Ball::default();
    let (field, noise) = (b.case.field(1), DataConfig::default());
    let data = common::ball_data(&b, &field, &noise, 16, &[0.4, 2.2]);
    let cfg = ContactoptConfig {
        points: 256,
        width: 16,
        neighbours: 16,
        batch_size: 8,
        perturbations: 4,
        epochs: 1,
        min_steps: 60,
        restarts: 2,
        restart_transl: 0.0,
        restart_rot_deg: 0.0,
        ..ContactoptConfig::default()
    };
    let _one = common::one_training();
    let tmp = tempfile::tempdir().unwrap();
    let spec = common::spec(&cfg, 0, &data, tmp.path().to_owned(), None);
    let (net, side) = train::fit::<DeepContact>(&spec, b.layer(), |_, _, _, _| {}).unwrap();
    assert!(side.stats.iter().all(|s| s.val_error.is_finite()));
    let inputs = common::sunk_and_raised(&b);
    let opt = ContactOpt {
        net: &net,
        layer: b.layer(),
        cfg: &cfg,
        seed: 0,
    };
    let f = b.case.field(6);
    let out = opt.refine(&f, &inputs).unwrap();
    // The optimisation lowers its own objective on every grasp: the contact the
    // network predicts from the input, and penetration. (A DeepContact trained this
    // briefly predicts the contact only roughly, so where the grasps end up is the next
    // test's, with the true contact as the target.)
    let obj = opt.object(&f).unwrap();
    let (hand_t, obj_t) = opt.predict(&inputs, (&obj.0, &obj.1)).unwrap();
    let cost = |p: &Tensor| {
        values(
            &opt.objective(&f, p, (&obj.0, &obj.1), &hand_t, &obj_t)
                .unwrap(),
        )
    };
    let (before, after) = (cost(&inputs), cost(&out.target));
    for (k, (a, z)) in before.iter().zip(&after).enumerate() {
        assert!(z < &(0.95 * a), "grasp {k}: objective {a} → {z}");
    }
}

#[test]
fn towards_the_true_contact_the_optimisation_lifts_a_sunk_grasp_and_lowers_a_raised_one() {
    // The optimisation alone, its target the touching grasps' own contact (what a
    // perfect DeepContact predicts): an untrained network only supplies the PCA basis,
    // here the identity's first 15 rows of the finger pose. Creating it draws from
    // libtorch's global generator, which a training in another test seeds and draws from.
    let _one = common::one_training();
    let b = Ball::default();
    let cfg = ContactoptConfig {
        points: 256,
        restarts: 1,
        restart_transl: 0.0,
        restart_rot_deg: 0.0,
        ..ContactoptConfig::default()
    };
    let net = DeepContact::new(&cfg, b.layer().num_vertices(), tch::Device::Cpu);
    let _g = tch::no_grad_guard();
    let eye = Tensor::eye(45, (Kind::Float, tch::Device::Cpu)).narrow(0, 0, 15);
    net.pca.shallow_clone().copy_(&eye);
    drop(_g);
    let opt = ContactOpt {
        net: &net,
        layer: b.layer(),
        cfg: &cfg,
        seed: 0,
    };
    let inputs = common::sunk_and_raised(&b);
    let f = b.case.field(6);
    let (o, n_o) = opt.object(&f).unwrap();
    let truth: Vec<f64> = [0.13, 0.13, 1.7, 1.7, 4.0, 4.0]
        .iter()
        .flat_map(|&phi| b.turned(phi))
        .collect();
    let truth = Tensor::from_slice(&truth)
        .view([6, 51])
        .to_kind(Kind::Float);
    let v = b.layer().forward_pose(&truth).unwrap().vertices;
    let (obj_t, hand_t) = contact_maps(&v, &o, &n_o).unwrap();
    let out = opt
        .towards(&f, &inputs, (&o, &n_o), &hand_t, &obj_t)
        .unwrap();
    common::assert_lifted_and_lowered(&b, &inputs, &out);
}
