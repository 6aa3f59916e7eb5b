//! The mapping function's properties and every cost's gradient against finite
//! differences, up to the full chain (a, l) → poses → hand → grid SDF → C_traj.

use mano::{HandLayer, HandParams, open_hand};
use sdf::grid::GridData;
use sdf::{ExactSdf, GridSdf};
use tch::{Device, Kind, Tensor};
use tpgp_opt::{costs, mapping};

const O: (Kind, Device) = (Kind::Double, Device::Cpu);

fn vals(t: &Tensor) -> Vec<f64> {
    Vec::<f64>::try_from(t.to_kind(Kind::Double).flatten(0, -1)).unwrap()
}

#[test]
fn mapping_starts_at_zero_ends_at_one_and_reduces_to_linear() {
    tch::manual_seed(1);
    let x = mapping::times(40, Kind::Double, Device::Cpu);
    let a = Tensor::randn([4, 7], O) * 3.0;
    let l = Tensor::randn([4, 7], O) * 3.0;
    let f = mapping::mapping(&x, &a, &l, mapping::Shape::paper(10.0));
    assert_eq!(f.size(), vec![4, 41, 7]);
    let first = vals(&f.select(1, 0));
    let last = vals(&f.select(1, 40));
    assert!(first.iter().all(|v| v.abs() < 1e-12));
    assert!(last.iter().all(|v| (v - 1.0).abs() < 1e-12));
    // σ = 1, or S(a) = S(l) = 0: F(x) = x.
    let xs = vals(&x);
    for (f, _) in [
        (
            mapping::mapping(&x, &a, &l, mapping::Shape::paper(1.0)),
            "σ = 1",
        ),
        (
            mapping::mapping(
                &x,
                &(a.ones_like() * -60.0),
                &(l.ones_like() * -60.0),
                mapping::Shape::paper(10.0),
            ),
            "S = 0",
        ),
    ] {
        let v = vals(&f);
        for (k, fv) in v.iter().enumerate() {
            let i = (k / 7) % 41;
            assert!((fv - xs[i]).abs() < 1e-12);
        }
    }
}

#[test]
fn mapping_is_monotone_while_the_linear_weight_is_non_negative() {
    tch::manual_seed(2);
    let x = mapping::times(200, Kind::Double, Device::Cpu);
    // Random weights with S(a) + S(l) ≤ 1.
    let sa = Tensor::rand([64, 3], O) * 0.999;
    let sl = (1.0 - &sa) * Tensor::rand([64, 3], O);
    let logit = |s: &Tensor| -> Tensor { (s / (s.ones_like() - s)).log() };
    let f = mapping::mapping(&x, &logit(&sa), &logit(&sl), mapping::Shape::paper(10.0));
    let steps = f.narrow(1, 1, 200) - f.narrow(1, 0, 200);
    assert!(f64::try_from(steps.min()).unwrap() >= -1e-12);
}

#[test]
fn the_ease_out_term_keeps_the_ends_and_monotony_and_removes_the_first_frames_jolt() {
    let shape = mapping::Shape {
        sigma: 10.0,
        accel: tpgp_config::AccelTerm::EaseOut,
    };
    let x = mapping::times(40, Kind::Double, Device::Cpu);
    // All weight on the accelerating term (S(a) = 1): F = 1 − (1 − x)^σ exactly.
    let a = Tensor::full([1, 1], 60.0, O);
    let l = Tensor::full([1, 1], -60.0, O);
    let f = vals(&mapping::mapping(&x, &a, &l, shape));
    for (i, v) in f.iter().enumerate() {
        let xi = i as f64 / 40.0;
        assert!((v - (1.0 - (1.0 - xi).powi(10))).abs() < 1e-12, "frame {i}");
    }
    assert!(f.windows(2).all(|w| w[1] >= w[0]));
    // The first window's third difference: the paper's root term (x^0.1 at
    // 0, 1/40, 2/40, 3/40) against ease-out's, which is 10·9·8/40³ ≈ 0.011 up to higher
    // order.
    let root = vals(&mapping::mapping(&x, &a, &l, mapping::Shape::paper(10.0)));
    let third = |v: &[f64]| v[3] - 3.0 * v[2] + 3.0 * v[1] - v[0];
    let r = (0..4)
        .map(|i| (i as f64 / 40.0).powf(0.1))
        .collect::<Vec<_>>();
    assert!((third(&root) - third(&r)).abs() < 1e-12);
    assert!(third(&root) > 0.6, "{}", third(&root));
    assert!(third(&f).abs() < 0.011, "{}", third(&f));
}

#[test]
fn trajectory_hits_both_endpoints() {
    tch::manual_seed(3);
    let (s, t) = (Tensor::randn([2, 51], O), Tensor::randn([2, 51], O));
    let (a, l) = (Tensor::randn([2, 51], O), Tensor::randn([2, 51], O));
    let x = mapping::times(40, Kind::Double, Device::Cpu);
    let f = mapping::trajectory(&s, &t, &a, &l, &x, mapping::Shape::paper(10.0));
    assert!(f64::try_from((f.select(1, 0) - &s).abs().max()).unwrap() < 1e-12);
    assert!(f64::try_from((f.select(1, 40) - &t).abs().max()).unwrap() < 1e-12);
}

/// Max relative difference between autograd and central differences of `f` at `x`.
fn gradcheck(x: &Tensor, f: impl Fn(&Tensor) -> Tensor) -> f64 {
    let xg = x.detach().set_requires_grad(true);
    f(&xg).sum(Kind::Double).backward();
    let g = vals(&xg.grad());
    let base = vals(x);
    let eps = 1e-6;
    let mut worst: f64 = 0.0;
    for k in (0..base.len()).step_by((base.len() / 30).max(1)) {
        let bump = |d: f64| {
            let mut v = base.clone();
            v[k] += d;
            f64::try_from(f(&Tensor::from_slice(&v).reshape(x.size())).sum(Kind::Double)).unwrap()
        };
        let fd = (bump(eps) - bump(-eps)) / (2.0 * eps);
        worst = worst.max((fd - g[k]).abs() / (1.0 + fd.abs()));
    }
    worst
}

#[test]
fn the_clearance_margin_holds_until_the_ramp_then_falls_to_zero_at_the_target() {
    let x = Tensor::from_slice(&[0.0, 0.5, 0.8, 0.9, 0.95, 1.0]);
    let m: Vec<f64> = Vec::try_from(costs::clearance_margin(&x, 0.01, 0.2)).unwrap();
    let expect = [0.01, 0.01, 0.01, 0.005, 0.0025, 0.0];
    for (a, b) in m.iter().zip(expect) {
        assert!((a - b).abs() < 1e-15, "{m:?}");
    }
}

#[test]
fn the_smoothness_term_is_the_mean_third_difference_times_t_cubed() {
    // Joints on cubics in the frame index, x_i = c·i³ (+ lower terms): every third
    // difference is 6c exactly, so C_smooth = mean_j 6·|c_j|·‖dir_j‖ · T³.
    let t = 10i64;
    let i = Tensor::arange(t + 1, O).view([1, -1, 1, 1]);
    let c = Tensor::from_slice(&[1e-4, -2e-4]).view([1, 1, 2, 1]);
    let dir = Tensor::from_slice(&[0.6, 0.0, 0.8, 0.0, 1.0, 0.0]).view([1, 1, 2, 3]);
    let joints = (&i * &i * &i * &c + &i * 0.01 + 0.3) * &dir;
    let got = f64::try_from(costs::smoothness(&joints).sum(Kind::Double)).unwrap();
    let expect = (6.0 * 1e-4 + 6.0 * 2e-4) / 2.0 * 1000.0;
    assert!((got - expect).abs() < 1e-9 * expect, "{got} vs {expect}");
    // A straight line at constant speed costs nothing (but the 1e-9 m at rest).
    let line = (&i * 0.01 + 0.3) * &dir;
    assert!(f64::try_from(costs::smoothness(&line).sum(Kind::Double)).unwrap() < 2e-6);
    let bent = (&i * &i * &i * &c + 0.1) * &dir;
    let worst = gradcheck(&bent, costs::smoothness);
    assert!(worst < 1e-4, "{worst}");
}

#[test]
fn each_cost_has_the_gradient_of_its_formula() {
    tch::manual_seed(4);
    // Keep values off the kinks of relu / abs.
    let sdf = (Tensor::rand([3, 5, 40], O) - 0.5) * 0.02;
    let sdf = &sdf + sdf.sign() * 1e-3;
    assert!(gradcheck(&sdf, costs::penetration) < 1e-7);
    let n = Tensor::randn([3, 41, 3], O);
    let target = Tensor::randn([3, 3], O);
    let target = &target / target.norm_scalaropt_dim(2, [-1], true);
    assert!(gradcheck(&n, |n| costs::direction(n, &target, 0.5)) < 1e-7);
    let a = Tensor::randn([3, 11], O);
    let l = Tensor::randn([3, 11], O) + 1.0;
    assert!(gradcheck(&a, |a| costs::regulariser(a, &l)) < 1e-7);
    let ptr = Tensor::rand([3, 41], O);
    let dir = Tensor::rand([3, 41], O);
    let reg = Tensor::rand([3], O);
    assert!(gradcheck(&ptr, |p| costs::trajectory_cost(p, &dir, &reg, [15.0, 1.0])) < 1e-7);
    let att = (Tensor::rand([3, 30], O) - 0.5) * 0.02;
    let att = &att + att.sign() * 1e-3;
    assert!(gradcheck(&att, costs::attraction) < 1e-7);
    let orig = Tensor::randn([3, 51], O);
    let refined = &orig + Tensor::randn([3, 51], O) * 0.1;
    let p0 = Tensor::rand([3], O);
    let c0 = Tensor::rand([3], O);
    assert!(
        gradcheck(&refined, |r| costs::grasp_cost(
            &p0,
            &c0,
            r,
            &orig,
            [100.0, 20.0, 0.2]
        )) < 1e-7
    );
    // C_dir vanishes within the cone, C_reg while the linear weight is non-negative.
    let same = costs::direction(&target.unsqueeze(1), &target, 3f64.sqrt() / 2.0);
    assert_eq!(f64::try_from(same.max()).unwrap(), 0.0);
    let zero = costs::regulariser(&Tensor::zeros([1, 4], O), &Tensor::full([1, 4], -1.0, O));
    assert_eq!(f64::try_from(zero.max()).unwrap(), 0.0);
}

#[test]
fn trajectory_cost_gradient_flows_from_the_object_to_the_timing_parameters() {
    // The whole chain of the w/o-HPoser variant: (a, l) → θ per frame → hand layer →
    // grid SDF → C_traj, checked by finite differences on the timing parameters.
    let h = open_hand();
    let layer = HandLayer::new(h, Device::Cpu, Kind::Double, true).unwrap();
    let ball = &sdf::objects::default_set(0)[3];
    let exact = ExactSdf::new(&ball.mesh, &ball.name).unwrap();
    let grid = GridData::sample(&exact, 0.004, 0.03, None).unwrap();
    let field = GridSdf::new(&[&grid], Device::Cpu, Kind::Double).unwrap();
    // Start 12 cm to the side, target with the palm centre 1 cm into the ball: the
    // linear path sweeps the hand through it.
    let (c, _) = mano::HandModel::palm_of(&h.rest_joints());
    let (lo, hi) = ball.mesh.bounds().unwrap();
    let centre = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let tgt_t = [0, 1, 2].map(|k| centre[k] - c[k] + if k == 1 { 0.045 } else { 0.0 });
    let mut start = vec![0.0; 51];
    let mut target = vec![0.0; 51];
    for k in 0..3 {
        target[k] = tgt_t[k];
        start[k] = tgt_t[k] + if k == 0 { 0.12 } else { 0.0 };
    }
    target[3..6].copy_from_slice(&[0.1, 0.2, -0.1]);
    target[6..].copy_from_slice(&mano::pose::fist(h).map(|x| 0.5 * x));
    let s = Tensor::from_slice(&start).view([1, 51]);
    let t = Tensor::from_slice(&target).view([1, 51]);
    let x = mapping::times(10, Kind::Double, Device::Cpu);
    tch::manual_seed(6);
    let l = Tensor::randn([1, 51], O) * 0.5 - 1.0;
    let cost = |a: &Tensor| {
        let f = mapping::trajectory(&s, &t, a, &l, &x, mapping::Shape::paper(10.0)); // [1, 11, 51]
        let out = layer.forward_pose(&f).unwrap();
        let v = out.vertices.reshape([1, -1, 3]);
        let d = field.lookup(&v).unwrap().reshape([1, 11, -1]);
        let ptr = costs::penetration(&d);
        let (_, n) = HandLayer::palm(&out.joints);
        let dir = costs::direction(&n, &n.select(1, 10), 3f64.sqrt() / 2.0);
        costs::trajectory_cost(&ptr, &dir, &costs::regulariser(a, &l), [15.0, 1.0])
    };
    let a = Tensor::randn([1, 51], O) * 0.5 - 1.0;
    let c0 = f64::try_from(cost(&a).sum(Kind::Double)).unwrap();
    assert!(c0 > 0.0, "the linear-ish path must penetrate the ball");
    let worst = gradcheck(&a, cost);
    assert!(worst < 1e-4, "relative gradient error {worst}");
}

/// How far to a fist the test hand is flexed: further, the linear-blend skinning folds
/// the palmar skin at the knuckles into itself and the mesh is no longer a solid.
const FLEX: f64 = 0.1;

/// The test hand's translation and global orientation.
const PLACE: [f64; 6] = [0.02, -0.01, 0.03, 0.3, -0.2, 0.1];

/// The test hand's finger pose `[1, 45]`: [`FLEX`] of the way to a fist.
fn test_pose() -> Tensor {
    Tensor::from_slice(&mano::pose::fist(open_hand()).map(|x| FLEX * x)).view([1, 45])
}

/// Vertices `[1, V, 3]` of the hand at [`PLACE`] with finger pose `theta`.
fn placed_vertices(layer: &HandLayer, theta: &Tensor) -> Tensor {
    let g = Tensor::from_slice(&PLACE).view([1, 6]);
    layer
        .forward(&HandParams {
            transl: &g.narrow(1, 0, 3),
            global_orient: &g.narrow(1, 3, 3),
            hand_pose: theta,
            betas: None,
        })
        .unwrap()
        .vertices
}

/// The test hand (f64): vertices `[1, V, 3]`, their normals, both flattened, and the
/// exact SDF of its closed mesh.
fn posed_hand(layer: &HandLayer) -> (Tensor, Tensor, Vec<f64>, Vec<f64>, ExactSdf) {
    let v = placed_vertices(layer, &test_pose());
    let n = layer.vertex_normals(&v);
    let (pv, pn) = (vals(&v), vals(&n));
    let pts: Vec<[f64; 3]> = pv.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    let exact = ExactSdf::new(&metrics::closed_hand(open_hand(), &pts), "posed hand").unwrap();
    (v, n, pv, pn, exact)
}

#[test]
fn vertex_normals_are_unit_and_point_out_of_the_posed_hand() {
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, true).unwrap();
    let (_, _, pv, pn, exact) = posed_hand(&layer);
    let (mut out, mut inside) = (0usize, 0usize);
    let count = pv.len() / 3;
    for i in 0..count {
        let p = [0, 1, 2].map(|k| pv[3 * i + k]);
        let d = [0, 1, 2].map(|k| pn[3 * i + k]);
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        assert!((len - 1.0).abs() < 1e-9, "vertex {i}: |n| = {len}");
        out += usize::from(exact.distance([0, 1, 2].map(|k| p[k] + 1.5e-3 * d[k])) > 0.0);
        inside += usize::from(exact.distance([0, 1, 2].map(|k| p[k] - 1.0e-3 * d[k])) < 0.0);
    }
    assert!(out * 100 >= 99 * count, "{out} of {count} out along n");
    assert!(
        inside * 100 >= 99 * count,
        "{inside} of {count} in against n"
    );
}

#[test]
fn object_depths_match_the_exact_depth_inside_the_hand_and_their_gradient_fd() {
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, true).unwrap();
    let (v, n, pv, pn, exact) = posed_hand(&layer);
    // Points near the surface: a vertex moved by −5…+5 mm along its normal and up to
    // 1 mm sideways.
    let mut rng = util::SplitMix(9);
    let count = pv.len() / 3;
    let pts: Vec<[f64; 3]> = (0..600)
        .map(|_| {
            let i = (rng.uniform() * count as f64) as usize % count;
            let u = -5e-3 + 1e-2 * rng.uniform();
            [0, 1, 2].map(|k| pv[3 * i + k] + u * pn[3 * i + k] + 1e-3 * (rng.uniform() - 0.5))
        })
        .collect();
    let o = Tensor::from_slice(&pts.concat()).view([1, -1, 3]);
    let depth = vals(&costs::object_depths(&o, &v, &n));
    let (mut inside, mut close, mut outside, mut zero) = (0, 0, 0, 0);
    for (p, d) in pts.iter().zip(&depth) {
        let s = exact.distance(*p);
        let truth = (-s - costs::OBJECT_DEPTH_TOLERANCE).max(0.0);
        if s < -1e-3 {
            inside += 1;
            close += usize::from((d - truth).abs() < 1e-3);
        } else if s > 1e-3 {
            outside += 1;
            zero += usize::from(*d == 0.0);
        }
    }
    assert!(
        inside > 150 && outside > 150,
        "{inside} inside, {outside} outside"
    );
    assert!(
        close * 100 >= 95 * inside,
        "{close} of {inside} within 1 mm"
    );
    assert!(
        zero * 100 >= 98 * outside,
        "{zero} of {outside} outside count 0"
    );
    // Padding far away counts nothing; the sum is C_obj.
    let far = Tensor::cat(&[&o, &Tensor::full([1, 5, 3], 1e3, O)], 1);
    let total = f64::try_from(costs::object_penetration(&far, &v, &n).sum(Kind::Double)).unwrap();
    assert!((total - depth.iter().sum::<f64>()).abs() < 1e-12);
    // The gradient through the vertices and their normals, from the hand pose.
    let pose = test_pose();
    let cost = |theta: &Tensor| {
        let v = placed_vertices(&layer, theta);
        costs::object_penetration(&o, &v, &layer.vertex_normals(&v))
    };
    assert!(f64::try_from(cost(&pose)).unwrap() > 0.01);
    let worst = gradcheck(&pose, cost);
    assert!(worst < 1e-4, "relative gradient error {worst}");
}
