//! The forward pass against independent truth: the rest mesh, rigid-motion identities,
//! finite differences, one-by-one evaluation.

use mano::{Finger, HandLayer, HandModel, HandParams, open_hand};
use tch::{Device, Kind, Tensor};

fn layer(kind: Kind) -> HandLayer {
    HandLayer::new(open_hand(), Device::Cpu, kind, true).unwrap()
}

fn t(v: &[f64], shape: &[i64]) -> Tensor {
    Tensor::from_slice(v).reshape(shape)
}

fn to_vec(x: &Tensor) -> Vec<f64> {
    Vec::<f64>::try_from(x.to_kind(Kind::Double).flatten(0, -1)).unwrap()
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
    f64::try_from(
        (a.to_kind(Kind::Double) - b.to_kind(Kind::Double))
            .abs()
            .max(),
    )
    .unwrap()
}

fn run(l: &HandLayer, tr: &Tensor, go: &Tensor, hp: &Tensor) -> mano::HandOutput {
    l.forward(&HandParams {
        transl: tr,
        global_orient: go,
        hand_pose: hp,
        betas: None,
    })
    .unwrap()
}

#[test]
fn zero_pose_is_the_rest_mesh() {
    let h = open_hand();
    let l = layer(Kind::Double);
    let z3 = Tensor::zeros([1, 3], (Kind::Double, Device::Cpu));
    let out = run(
        &l,
        &z3,
        &z3,
        &Tensor::zeros([1, 45], (Kind::Double, Device::Cpu)),
    );
    let vt: Vec<f64> = h.v_template.iter().flatten().copied().collect();
    let rest = t(&vt, &[1, -1, 3]);
    assert!(max_abs_diff(&out.vertices, &rest) < 1e-12);
    let j: Vec<f64> = h.rest_joints().iter().flatten().copied().collect();
    assert!(max_abs_diff(&out.joints, &t(&j, &[1, 16, 3])) < 1e-12);
}

#[test]
fn keypoints_follow_manopths_order() {
    let h = open_hand();
    let l = layer(Kind::Double);
    let z3 = Tensor::zeros([3], (Kind::Double, Device::Cpu));
    let out = run(
        &l,
        &z3,
        &z3,
        &Tensor::zeros([45], (Kind::Double, Device::Cpu)),
    );
    let kp = to_vec(&out.keypoints);
    let j = h.rest_joints();
    let v = |i: u32| h.v_template[i as usize];
    // wrist, thumb (13,14,15,tip), index (1,2,3,tip), middle, ring (10..12), little (7..9)
    let expect: Vec<[f64; 3]> = vec![
        j[0],
        j[13],
        j[14],
        j[15],
        v(h.tip_ids[0]),
        j[1],
        j[2],
        j[3],
        v(h.tip_ids[1]),
        j[4],
        j[5],
        j[6],
        v(h.tip_ids[2]),
        j[10],
        j[11],
        j[12],
        v(h.tip_ids[3]),
        j[7],
        j[8],
        j[9],
        v(h.tip_ids[4]),
    ];
    for (k, e) in expect.iter().enumerate() {
        for c in 0..3 {
            assert!((kp[3 * k + c] - e[c]).abs() < 1e-12, "keypoint {k}");
        }
    }
}

#[test]
fn global_orient_rotates_about_the_wrist_and_transl_adds() {
    let h = open_hand();
    let l = layer(Kind::Double);
    let aa = [0.3, -1.1, 0.7];
    let tr = [0.05, -0.2, 0.4];
    let out = run(
        &l,
        &t(&tr, &[3]),
        &t(&aa, &[3]),
        &Tensor::zeros([45], (Kind::Double, Device::Cpu)),
    );
    // Independent rotation: Rodrigues in plain f64.
    let th = (aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2]).sqrt();
    let k = aa.map(|x| x / th);
    let rot = |p: [f64; 3]| {
        let kxp = [
            k[1] * p[2] - k[2] * p[1],
            k[2] * p[0] - k[0] * p[2],
            k[0] * p[1] - k[1] * p[0],
        ];
        let kdp = k[0] * p[0] + k[1] * p[1] + k[2] * p[2];
        [0, 1, 2].map(|c| p[c] * th.cos() + kxp[c] * th.sin() + k[c] * kdp * (1.0 - th.cos()))
    };
    let j0 = h.rest_joints()[0];
    let got = to_vec(&out.vertices);
    for (i, v) in h.v_template.iter().enumerate() {
        let r = rot([v[0] - j0[0], v[1] - j0[1], v[2] - j0[2]]);
        for c in 0..3 {
            // MANO's ‖θ + 1e-8‖ perturbs the angle by ~1e-8 rad: ~1e-9 m here.
            assert!((got[3 * i + c] - (r[c] + j0[c] + tr[c])).abs() < 1e-8);
        }
    }
}

#[test]
fn rotating_one_joint_moves_only_its_finger_rigidly_at_the_tip() {
    let h = open_hand();
    let l = layer(Kind::Double);
    let frames = h.rest_frames();
    let angle = 0.6;
    let mut hp = [0.0; 45];
    for c in 0..3 {
        hp[c] = frames[0].flexion_axis[c] * angle; // joint 1 = index MCP
    }
    let z3 = Tensor::zeros([3], (Kind::Double, Device::Cpu));
    let out = run(&l, &z3, &z3, &t(&hp, &[45]));
    let got = to_vec(&out.vertices);
    let j1 = h.rest_joints()[1];
    let mut moved_index = 0;
    for (i, v) in h.v_template.iter().enumerate() {
        let w = &h.weights[i * 16..(i + 1) * 16];
        let d = (0..3)
            .map(|c| (got[3 * i + c] - v[c]).powi(2))
            .sum::<f64>()
            .sqrt();
        if w[1] + w[2] + w[3] == 0.0 {
            assert!(d < 1e-12, "vertex {i} without index weight moved {d}");
        } else if (w[1] + w[2] + w[3] - 1.0).abs() < 1e-9 {
            // Fully on the index chain: a rigid rotation about J1 by `angle`.
            let r = (0..3).map(|c| (v[c] - j1[c]).powi(2)).sum::<f64>().sqrt();
            let axial = (0..3)
                .map(|c| (v[c] - j1[c]) * frames[0].flexion_axis[c])
                .sum::<f64>();
            let expect = 2.0 * (r * r - axial * axial).sqrt() * (angle / 2.0).sin();
            assert!(
                (d - expect).abs() < 1e-8,
                "vertex {i}: moved {d}, expected {expect}"
            );
            moved_index += 1;
        }
    }
    assert!(moved_index > 50, "only {moved_index} index vertices");
    // Flexion turns the fingertip toward the palm side.
    let tip = h.tip_ids[Finger::Index.tip_slot()] as usize;
    let (_, n) = HandModel::palm_of(&h.rest_joints());
    let disp: f64 = (0..3)
        .map(|c| (got[3 * tip + c] - h.v_template[tip][c]) * n[c])
        .sum();
    assert!(disp > 0.02, "index tip moved {disp} m toward the palm side");
}

#[test]
fn batched_equals_one_by_one() {
    let l = layer(Kind::Float);
    tch::manual_seed(3);
    let opts = (Kind::Float, Device::Cpu);
    let tr = Tensor::randn([2, 3, 3], opts) * 0.1;
    let go = Tensor::randn([2, 3, 3], opts);
    let hp = Tensor::randn([2, 3, 45], opts) * 0.4;
    let all = run(&l, &tr, &go, &hp);
    assert_eq!(
        all.vertices.size(),
        vec![2, 3, open_hand().num_vertices() as i64, 3]
    );
    assert_eq!(all.keypoints.size(), vec![2, 3, 21, 3]);
    for b in 0..2 {
        for i in 0..3 {
            let one = run(&l, &tr.get(b).get(i), &go.get(b).get(i), &hp.get(b).get(i));
            assert!(max_abs_diff(&one.vertices, &all.vertices.get(b).get(i)) < 1e-6);
            assert!(max_abs_diff(&one.keypoints, &all.keypoints.get(b).get(i)) < 1e-6);
        }
    }
}

/// Central finite differences of a scalar probe of the vertices against autograd.
fn gradcheck(which: usize) {
    let l = layer(Kind::Double);
    tch::manual_seed(11 + which as i64);
    let opts = (Kind::Double, Device::Cpu);
    let mut inputs = [
        Tensor::randn([2, 3], opts) * 0.05,
        Tensor::randn([2, 3], opts) * 0.8,
        Tensor::randn([2, 45], opts) * 0.5,
        Tensor::randn([2, 10], opts),
    ];
    let probe = Tensor::randn([2, open_hand().num_vertices() as i64, 3], opts);
    let f = |x: &[Tensor; 4]| {
        let out = l
            .forward(&HandParams {
                transl: &x[0],
                global_orient: &x[1],
                hand_pose: &x[2],
                betas: Some(&x[3]),
            })
            .unwrap();
        (out.vertices * &probe).sum(Kind::Double) + out.keypoints.square().sum(Kind::Double)
    };
    inputs[which] = inputs[which].set_requires_grad(true);
    f(&inputs).backward();
    let grad = to_vec(&inputs[which].grad());
    let base = inputs[which].detach();
    let n = base.numel();
    let eps = 1e-6;
    let mut worst: f64 = 0.0;
    for k in (0..n).step_by(n.div_ceil(24).max(1)) {
        let mut e = vec![0.0; n];
        e[k] = eps;
        let d = t(&e, &base.size());
        let mut plus = inputs.each_ref().map(|x| x.detach());
        let mut minus = inputs.each_ref().map(|x| x.detach());
        plus[which] = &base + &d;
        minus[which] = &base - &d;
        let fd =
            (f64::try_from(f(&plus)).unwrap() - f64::try_from(f(&minus)).unwrap()) / (2.0 * eps);
        worst = worst.max((fd - grad[k]).abs() / (1.0 + fd.abs()));
    }
    assert!(
        worst < 1e-6,
        "input group {which}: relative gradient error {worst}"
    );
}

#[test]
fn gradient_wrt_transl_matches_finite_differences() {
    gradcheck(0);
}
#[test]
fn gradient_wrt_global_orient_matches_finite_differences() {
    gradcheck(1);
}
#[test]
fn gradient_wrt_hand_pose_matches_finite_differences() {
    gradcheck(2);
}
#[test]
fn gradient_wrt_betas_matches_finite_differences() {
    gradcheck(3);
}

#[test]
fn shape_errors_are_errors_not_panics() {
    let l = layer(Kind::Float);
    let o = (Kind::Float, Device::Cpu);
    let z3 = Tensor::zeros([2, 3], o);
    let bad = [
        (
            Tensor::zeros([2, 3], o),
            Tensor::zeros([2, 44], o),
            "hand_pose",
        ),
        (
            Tensor::zeros([3, 3], o),
            Tensor::zeros([2, 45], o),
            "transl",
        ),
    ];
    for (tr, hp, what) in bad {
        let e = l
            .forward(&HandParams {
                transl: &tr,
                global_orient: &z3,
                hand_pose: &hp,
                betas: None,
            })
            .err()
            .unwrap_or_else(|| panic!("{what} accepted"));
        assert!(e.to_string().contains(what), "{e}");
    }
    let b = Tensor::zeros([2, 11], o);
    let hp = Tensor::zeros([2, 45], o);
    let e = l.forward(&HandParams {
        transl: &z3,
        global_orient: &z3,
        hand_pose: &hp,
        betas: Some(&b),
    });
    assert!(e.is_err());
}

#[test]
fn beta_zero_scales_the_hand_about_the_wrist() {
    let h = open_hand();
    let l = layer(Kind::Double);
    let o = (Kind::Double, Device::Cpu);
    let z3 = Tensor::zeros([3], o);
    let mut b = [0.0; 10];
    b[0] = 1.0;
    let out = l
        .forward(&HandParams {
            transl: &z3,
            global_orient: &z3,
            hand_pose: &Tensor::zeros([45], o),
            betas: Some(&t(&b, &[10])),
        })
        .unwrap();
    let vt: Vec<f64> = h.v_template.iter().flatten().copied().collect();
    assert!(max_abs_diff(&out.vertices, &(t(&vt, &[-1, 3]) * 1.1)) < 1e-12);
}

#[test]
fn hands_mean_is_added_unless_flat_and_pca_maps_through_components() {
    let mut m = open_hand().clone();
    // A rotation-like orthonormal basis: the identity permuted; mean = small flexion.
    let mut comps = vec![0.0; 45 * 45];
    for i in 0..45 {
        comps[i * 45 + (i * 7) % 45] = 1.0;
    }
    m.hands_components = Some(comps);
    for (i, x) in m.hands_mean.iter_mut().enumerate() {
        *x = 0.01 * i as f64;
    }
    let o = (Kind::Double, Device::Cpu);
    let flat = HandLayer::new(&m, Device::Cpu, Kind::Double, true).unwrap();
    let mean = HandLayer::new(&m, Device::Cpu, Kind::Double, false).unwrap();
    let z3 = Tensor::zeros([3], o);
    let with_mean = run(&mean, &z3, &z3, &Tensor::zeros([45], o));
    let explicit = run(&flat, &z3, &z3, &t(&m.hands_mean, &[45]));
    assert!(max_abs_diff(&with_mean.vertices, &explicit.vertices) < 1e-12);

    let coeffs = Tensor::from_slice(&[0.5f64, -0.2, 0.1]);
    let hp = flat.pca_to_hand_pose(&coeffs).unwrap();
    let v = to_vec(&hp);
    assert_eq!(v[0], 0.5);
    assert_eq!(v[7], -0.2);
    assert_eq!(v[14], 0.1);
    assert_eq!(v.iter().filter(|x| **x != 0.0).count(), 3);
    assert!(layer(Kind::Double).pca_to_hand_pose(&coeffs).is_err());
}

#[test]
fn palm_normal_tensor_matches_the_cpu_formula() {
    let h = open_hand();
    let j = h.rest_joints();
    let (c, n) = HandModel::palm_of(&j);
    let jt = t(&j.iter().flatten().copied().collect::<Vec<_>>(), &[16, 3]);
    let (ct, nt) = HandLayer::palm(&jt);
    assert!(max_abs_diff(&ct, &t(&c, &[3])) < 1e-12);
    assert!(max_abs_diff(&nt, &t(&n, &[3])) < 1e-12);
}

#[test]
fn joint_transforms_move_each_link_rigidly() {
    // A vertex carried only by joint j moves exactly by joint j's rigid motion.
    let h = open_hand();
    let l = layer(Kind::Double);
    tch::manual_seed(5);
    let o = (Kind::Double, Device::Cpu);
    let out = run(
        &l,
        &(Tensor::randn([3], o) * 0.1),
        &Tensor::randn([3], o),
        &(Tensor::randn([45], o) * 0.4),
    );
    let r = to_vec(&out.joint_rotations);
    let t = to_vec(&out.joint_translations);
    let v = to_vec(&out.vertices);
    let mut checked = 0;
    for (i, w) in h.weights.chunks(16).enumerate() {
        let Some(j) = (0..16).find(|&j| w[j] == 1.0) else {
            continue;
        };
        let x = h.v_template[i];
        for a in 0..3 {
            let p = (0..3).map(|b| r[j * 9 + a * 3 + b] * x[b]).sum::<f64>() + t[j * 3 + a];
            assert!((p - v[3 * i + a]).abs() < 1e-12);
        }
        checked += 1;
    }
    assert!(checked > 300, "{checked}");
}

#[test]
fn forward_pose_is_forward_on_the_51_value_layout() {
    let l = layer(Kind::Double);
    let v: Vec<f64> = (0..2 * 3 * 51)
        .map(|i| ((i * 37) % 23) as f64 * 0.01 - 0.1)
        .collect();
    let p = t(&v, &[2, 3, 51]);
    let a = l.forward_pose(&p).unwrap();
    let b = run(
        &l,
        &p.narrow(-1, 0, 3),
        &p.narrow(-1, 3, 3),
        &p.narrow(-1, 6, 45),
    );
    assert_eq!(
        a.vertices.size(),
        vec![2, 3, open_hand().num_vertices() as i64, 3]
    );
    assert_eq!(max_abs_diff(&a.vertices, &b.vertices), 0.0);
    assert_eq!(max_abs_diff(&a.keypoints, &b.keypoints), 0.0);
    let e = l
        .forward_pose(&Tensor::zeros([2, 50], (Kind::Double, Device::Cpu)))
        .err()
        .expect("a 50-value pose accepted");
    assert!(
        e.to_string().contains("pose") && e.to_string().contains("51"),
        "{e}"
    );
}
