//! GraspTTA: its three adaptation terms and the pseudo contact map against hand-computed
//! values, the object points and contact vertices it works on, exact resume and reload
//! of ContactNet's training, and what the adaptation does to a sunk and a raised grasp.

use mano::{Part, open_hand};
use refiners::grasptta::{self, ContactNet, Tta, contact_vertices, object_points, pseudo_cmap};
use refiners::train;
use tch::{Kind, Tensor};
mod common;

use test_fixtures::Ball;
use tpgp_config::{DataConfig, GraspttaConfig};
use tpgp_opt::GraspRefiner;

fn scalar(t: &Tensor) -> f64 {
    f64::try_from(t.sum(Kind::Double)).unwrap()
}

fn t3(x: &[[f64; 3]]) -> Tensor {
    Tensor::from_slice(x.as_flattened()).view([1, x.len() as i64, 3])
}

#[test]
fn the_three_terms_and_the_contact_map_match_hand_computed_values() {
    // Two hand vertices (outward normals +z and +x); vertex 1 is the contact set.
    let v = t3(&[[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]);
    let n = t3(&[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]);
    // Point 0 is 3 mm inside the hand under vertex 0, point 1 is 3 mm outside vertex 1,
    // point 2 is 5 cm away (beyond the 2 cm contact range).
    let o = t3(&[[0.0, 0.0, -0.003], [0.013, 0.0, 0.0], [0.0, 0.05, 0.0]]);
    let target = [1.0, 0.5, 0.0];
    let [contact, consistency, penetration] = grasptta::tta_terms(
        &v,
        &n,
        &o,
        &Tensor::from_slice(&target).view([1, 3]),
        &Tensor::from_slice(&[1i64]),
    );
    let per_point = 3000.0 / 3.0;
    let c = |d: f64| 1.0 - 2.0 * (1.0 / (1.0 + (-200.0 * d).exp()) - 0.5);
    let d = [0.003, 0.003, 0.05];
    let want_consistency =
        1e-4 * per_point * (0..3).map(|i| (c(d[i]) - target[i]).powi(2)).sum::<f64>();
    let want_penetration = 120.0 * per_point * 0.003f64.powi(2);
    // Points 0 and 1 are in range; their squared distances to vertex 1.
    let want_contact =
        2.5 * 3000.0 * ((0.01f64.powi(2) + 0.003f64.powi(2)) + 0.003f64.powi(2)) / 2.0;
    for (got, want) in [
        (scalar(&contact), want_contact),
        (scalar(&consistency), want_consistency),
        (scalar(&penetration), want_penetration),
    ] {
        assert!((got - want).abs() < 1e-6 * want, "{got} vs {want}");
    }
    let m: Vec<f64> = Vec::try_from(pseudo_cmap(&Tensor::from_slice(&[0.0, 0.01, 0.03]))).unwrap();
    assert!((m[0] - 1.0).abs() < 1e-12);
    assert!((m[1] - c(0.01)).abs() < 1e-12 && (m[2] - 0.004_945_7).abs() < 1e-6);
}

#[test]
fn object_points_lie_on_the_surface_and_the_contact_vertices_face_the_object() {
    let b = Ball::default();
    let f = b.case.field(2);
    let o = object_points(&f, 200, Kind::Double).unwrap();
    assert_eq!(o.size(), [2, 200, 3]);
    // The same points for every row of the same grid, and on a second call.
    assert!(o.get(0).equal(&o.get(1)));
    assert!(o.equal(&object_points(&f, 200, Kind::Double).unwrap()));
    let d = f.lookup(&o.to_kind(Kind::Float)).unwrap();
    let worst = f64::try_from(d.abs().max()).unwrap();
    // Newton's steps land within 0.1 h of the interpolated surface (h = 3 mm).
    assert!(worst < 3e-4, "{worst}");
    // Spread over the ball, not bunched: the points' extent is most of its diameter.
    let (lo, hi) = b.case.ball.bounds().unwrap();
    let ext = f64::try_from(o.get(0).select(1, 2).max() - o.get(0).select(1, 2).min()).unwrap();
    assert!(ext > 0.8 * (hi[2] - lo[2]), "{ext}");

    let model = open_hand();
    let ids: Vec<i64> = Vec::try_from(contact_vertices(model)).unwrap();
    let palm = model.palm_contact_vertices(0.02);
    let parts = model.part_labels();
    assert!(palm.len() >= 4, "{} palm contact vertices", palm.len());
    assert!(palm.iter().all(|&i| parts[i as usize] == Part::Palm));
    assert!(palm.iter().all(|&i| ids.contains(&i64::from(i))));
    // In the rest pose the palm faces −y for the open hand's right hand: the contact
    // palm vertices lie on the palm's side of its centre.
    let (c, nrm) = mano::HandModel::palm_of(&model.rest_joints());
    let side: f64 = palm
        .iter()
        .map(|&i| {
            let v = model.v_template[i as usize];
            (0..3).map(|k| (v[k] - c[k]) * nrm[k]).sum::<f64>()
        })
        .sum::<f64>()
        / palm.len() as f64;
    assert!(side > 0.0, "{side}");
}

fn small() -> GraspttaConfig {
    GraspttaConfig {
        points: 128,
        global: 32,
        batch_size: 4,
        perturbations: 1,
        epochs: 3,
        min_steps: 0,
        tta_iters: 20,
        ..GraspttaConfig::default()
    }
}

#[test]
fn contactnet_resumes_exactly_and_a_reloaded_one_adapts_the_same() {
    let b = Ball::default();
    let (field, noise) = (b.case.field(1), DataConfig::default());
    let data = common::ball_data(&b, &field, &noise, 8, &[0.3, 2.0]);
    let cfg = small();
    let _one = common::one_training();
    let tmp = tempfile::tempdir().unwrap();
    // The adaptation's settings do not change the network; a network setting does.
    let tta = GraspttaConfig {
        tta_iters: 5,
        weights: [1.0, 0.0, 2.0],
        ..cfg.clone()
    };
    let wider = GraspttaConfig {
        global: 16,
        ..cfg.clone()
    };
    let (mut whole, _) =
        common::assert_resumes_exactly::<ContactNet>(&b, &data, tmp.path(), [&cfg, &tta, &wider]);
    // RefineNet's loader refuses ContactNet's folder by its sidecar's name.
    assert!(train::load(&tmp.path().join("a"), b.layer(), "open-hand").is_err());

    let (loaded, _) =
        train::load_learner::<ContactNet>(&tmp.path().join("a"), b.layer(), "open-hand").unwrap();
    let inputs = Tensor::from_slice(&[b.turned(0.5), b.turned(1.5)].concat())
        .view([2, 51])
        .to_kind(Kind::Float);
    let f2 = b.case.field(2);
    let contact = contact_vertices(open_hand());
    let adapt = |net: &ContactNet| {
        Tta {
            net,
            layer: b.layer(),
            contact: contact.shallow_clone(),
            cfg: &cfg,
        }
        .refine(&f2, &inputs)
        .unwrap()
    };
    // Frozen as a loaded one is: libtorch's kernels for weights that require a gradient
    // round differently in the last bit even under no_grad (measured, 2e-13).
    whole.vs.freeze();
    let (r1, r2) = (adapt(&whole), adapt(&loaded));
    assert!(r1.target.equal(&r2.target));
    let moved = f64::try_from((&r1.target - &inputs).abs().max()).unwrap();
    assert!(moved > 1e-4, "the adaptation moved nothing");
    // A step far too large: the rows that fly off are failures, with their input back.
    let wild = GraspttaConfig {
        tta_lr: 1.0,
        ..cfg.clone()
    };
    let r = Tta {
        net: &loaded,
        layer: b.layer(),
        contact: contact.shallow_clone(),
        cfg: &wild,
    }
    .refine(&f2, &inputs)
    .unwrap();
    for (i, st) in r.status.iter().enumerate() {
        let tpgp_opt::Status::Failed(why) = st else {
            panic!("row {i}: {st:?}");
        };
        assert!(why.contains("diverged"), "{why}");
        assert!(r.target.get(i as i64).equal(&inputs.get(i as i64)));
    }
    let e = train::load_learner::<ContactNet>(&tmp.path().join("a"), b.layer(), "mano")
        .err()
        .unwrap();
    assert!(e.to_string().contains("open-hand"), "{e}");
}

#[test]
fn the_adaptation_lifts_a_sunk_grasp_and_lowers_a_raised_one() {
    let b = Ball::default();
    let (field, noise) = (b.case.field(1), DataConfig::default());
    let data = common::ball_data(&b, &field, &noise, 16, &[]);
    let cfg = GraspttaConfig {
        points: 256,
        global: 64,
        batch_size: 8,
        perturbations: 4,
        epochs: 1,
        min_steps: 60,
        ..GraspttaConfig::default()
    };
    let _one = common::one_training();
    let tmp = tempfile::tempdir().unwrap();
    let spec = common::spec(&cfg, 0, &data, tmp.path().to_owned(), None);
    let (net, _) = train::fit::<ContactNet>(&spec, b.layer(), |_, _, _, _| {}).unwrap();
    let inputs = common::sunk_and_raised(&b);
    let out = Tta {
        net: &net,
        layer: b.layer(),
        contact: contact_vertices(open_hand()),
        cfg: &cfg,
    }
    .refine(&b.case.field(6), &inputs)
    .unwrap();
    common::assert_lifted_and_lowered(&b, &inputs, &out.target);
}
