//! TPGP bends a trajectory whose straight line runs through an object around it, keeps
//! the end on the target, is independent of its batch, and JTO improves the target.

use mano::{HandLayer, open_hand};
use sdf::GridSdf;
use sdf::grid::GridData;
use tch::{Device, Kind, Tensor};
use tpgp_config::{Config, FingerTiming, RotationCentre, TimeBase};
use tpgp_opt::{GraspTerms, Planner, Status};

use test_fixtures::{Case, case};

fn row(v: &[f64]) -> Tensor {
    Tensor::from_slice(v).view([1, 51]).to_kind(Kind::Float)
}

/// The case's target lowered by `depth` metres into the ball, its fingers closed to
/// `closing` of the fist.
fn sunk_target(c: &Case, depth: f64, closing: f64) -> Vec<f64> {
    let mut target = c.target.clone();
    target[2] -= depth;
    target[6..].copy_from_slice(&mano::pose::fist(open_hand()).map(|x| closing * x));
    target
}

fn planner<'a>(c: &'a Case, cfg: &'a Config) -> Planner<'a> {
    Planner {
        layer: &c.layer,
        config: &cfg.planner,
        jto: &cfg.jto,
        attraction: tpgp_opt::attraction_vertices(open_hand(), cfg.jto.attraction),
        prior: None,
        preshape: None,
    }
}

/// (TPV, the worst frame's overlap), cm³.
fn tpv(case: &Case, frames: &Tensor) -> (f64, f64) {
    let h = open_hand();
    let cfg = Config::default();
    let out = planner(case, &cfg).hand(frames).unwrap();
    let v: Vec<f64> = Vec::try_from(out.vertices.to_kind(Kind::Double).flatten(0, -1)).unwrap();
    let nv = h.num_vertices() * 3;
    let meshes: Vec<mesh::TriMesh> = v
        .chunks(nv)
        .map(|f| {
            metrics::closed_hand(
                h,
                &f.chunks(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>(),
            )
        })
        .collect();
    let obj = metrics::VoxelisedObject::new(&case.ball, 0.005).unwrap();
    let pv = metrics::penetration_volumes(&meshes, &obj).unwrap();
    (
        pv.tpv_cm3,
        pv.per_frame_cm3.iter().copied().fold(0.0, f64::max),
    )
}

#[test]
fn tpgp_bends_the_trajectory_around_the_object_and_ends_on_the_target() {
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.enabled = false;
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let planner = planner(&c, &cfg);
    let (s, t) = (row(&c.start), row(&c.target));
    let plan = planner.plan(&field, &s, &t).unwrap();
    let linear = planner.linear(&s, &t);
    let ((tl, worst), (to, _)) = (tpv(&c, &linear.get(0)), tpv(&c, &plan.frames.get(0)));
    println!(
        "TPV linear {tl:.2} cm³ (worst frame {worst:.1}) → TPGP {to:.2} cm³ after {} iterations ({:?}, {:.2} s); C_traj {:.3} → {:.3}",
        plan.history[0].len(),
        plan.status[0],
        plan.seconds,
        plan.history[0][0],
        plan.history[0].last().unwrap()
    );
    assert!(
        worst > 5.0,
        "the straight line must go through the ball (worst frame {worst} cm³)"
    );
    assert!(to <= 0.5 * tl, "TPV {tl} → {to}: not halved");
    // Without JTO the end pose is the target, exactly.
    let end = plan.frames.get(0).get(cfg.planner.frames as i64);
    assert!(f64::try_from((end - t.get(0)).abs().max()).unwrap() < 1e-6);
}

#[test]
fn a_sample_plans_the_same_alone_and_inside_a_batch_of_32_with_other_objects() {
    let c = case();
    let mut cfg = Config::default();
    cfg.planner.max_iters = 30;
    cfg.jto.iters = 10;
    let planner = planner(&c, &cfg);
    let (s, t) = (row(&c.start), row(&c.target));
    let one = planner
        .plan(
            &GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap(),
            &s,
            &t,
        )
        .unwrap();
    // A batch of 32: the same problem in slot 5; the others shifted sideways (y) by a
    // few millimetres each, and every third of them planning around a can instead of
    // the ball (a lattice of another size), so samples stop at different iterations.
    let b = 32;
    let slot = 5;
    let can = {
        let o = &sdf::objects::default_set(0)[0];
        let e = sdf::ExactSdf::new(&o.mesh, &o.name).unwrap();
        GridData::sample(&e, 0.003, 0.15, None).unwrap()
    };
    assert_ne!(can.dims, c.grid.dims);
    let dy: Vec<f32> = (0..b)
        .map(|i| {
            if i == slot {
                0.0
            } else {
                0.004 * i as f32 - 0.06
            }
        })
        .collect();
    let dy = Tensor::from_slice(&dy).view([b as i64, 1]);
    let zeros = Tensor::zeros([b as i64, 1], (Kind::Float, Device::Cpu));
    let off = Tensor::cat(&[&zeros, &dy, &zeros.repeat([1, 49])], 1);
    let sb = s.repeat([b as i64, 1]) + &off;
    let tb = t.repeat([b as i64, 1]) + &off;
    let grids: Vec<&GridData> = (0..b)
        .map(|i| {
            if i != slot && i % 3 == 0 {
                &can
            } else {
                &c.grid
            }
        })
        .collect();
    let many = planner
        .plan(
            &GridSdf::new(&grids, Device::Cpu, Kind::Float).unwrap(),
            &sb,
            &tb,
        )
        .unwrap();
    let lengths: std::collections::BTreeSet<usize> = many.history.iter().map(Vec::len).collect();
    assert!(
        lengths.len() > 1,
        "all samples stopped together: {lengths:?}"
    );
    let diff = f64::try_from(
        (many.frames.get(slot as i64) - one.frames.get(0))
            .abs()
            .max(),
    )
    .unwrap();
    assert!(
        diff < 1e-4,
        "slot {slot} differs from the lone run by {diff}"
    );
    assert_eq!(many.history[slot].len(), one.history[0].len());
    for (x, y) in many.history[slot].iter().zip(&one.history[0]) {
        assert!(
            (x - y).abs() <= 1e-5 * y.abs().max(1.0),
            "C_traj {x} vs {y}"
        );
    }
}

#[test]
fn one_joint_pass_gives_the_trajectory_and_grasp_costs_of_two_separate_ones() {
    let plain = joint_pass_against_separate(&Config::default());
    // With the skeleton's term, whose gradient reaches the pose through the joints too.
    let mut cfg = Config::default();
    cfg.planner.skeleton = 10.0;
    cfg.planner.skeleton_margin = 0.01;
    let boned = joint_pass_against_separate(&cfg);
    assert!(
        boned.0 > plain.0 + 1e-3 && boned.1 > plain.1 + 1e-3,
        "the skeleton should add to both costs: {plain:?} → {boned:?}"
    );
}

/// The joint pass's C_traj and C_grasp and their gradients against the separate
/// passes' under `cfg`; returns the joint pass's (C_traj, C_grasp).
fn joint_pass_against_separate(cfg: &Config) -> (f64, f64) {
    let c = case();
    let mut planner = planner(&c, cfg);
    let (layer, field) = in_f64(&c);
    planner.layer = &layer;
    let row = |v: &[f64]| Tensor::from_slice(v).view([1, 51]);
    let (s, t) = (row(&c.start), row(&c.target));
    // A refined target a little lower and with the fingers bent, (a, l) off zero.
    let r0 = &t
        + Tensor::cat(
            &[
                Tensor::from_slice(&[0.0, 0.0, -0.02, 0.0, 0.0, 0.0]).view([1, 6]),
                Tensor::full([1, 45], 0.2, (Kind::Double, Device::Cpu)),
            ],
            1,
        );
    let al0 = Tensor::linspace(-1.5, 0.5, 102, (Kind::Double, Device::Cpu)).view([1, 102]);
    // The joint pass as the planner runs it (the open hand's CPU pass, its backward
    // deferred), the separate ones through libtorch's layer.
    let grads = |joint: bool| {
        let al = al0.detach().set_requires_grad(true);
        let r = r0.detach().set_requires_grad(true);
        let (a, l) = (al.narrow(1, 0, 51), al.narrow(1, 51, 51));
        let mut pending = Vec::new();
        let (traj, grasp) = if joint {
            let (c1, g) = planner
                .joint_costs(
                    &field,
                    &s,
                    &r,
                    &t,
                    &a,
                    &l,
                    true,
                    None,
                    GraspTerms::default(),
                    Some(&mut pending),
                )
                .unwrap();
            (c1, g.unwrap())
        } else {
            (
                planner
                    .trajectory_cost(&field, &s, &r.detach(), &a, &l)
                    .unwrap(),
                planner.grasp_cost(&field, &r, &t, None).unwrap(),
            )
        };
        (&traj + &grasp).sum(Kind::Double).backward();
        assert_eq!(pending.len(), usize::from(joint));
        planner.finish_backward(pending).unwrap();
        let v = |x: &Tensor| f64::try_from(x.sum(Kind::Double)).unwrap();
        (v(&traj), v(&grasp), al.grad(), r.grad())
    };
    let (t1, g1, ga1, gr1) = grads(true);
    let (t2, g2, ga2, gr2) = grads(false);
    assert!(
        g1 > 1.0,
        "the refined target should penetrate (C_grasp {g1})"
    );
    assert!(
        (t1 - t2).abs() < 1e-9 * t2.abs().max(1.0),
        "C_traj {t1} vs {t2}"
    );
    assert!(
        (g1 - g2).abs() < 1e-9 * g2.abs().max(1.0),
        "C_grasp {g1} vs {g2}"
    );
    for (x, y, what) in [(ga1, ga2, "∂/∂(a, l)"), (gr1, gr2, "∂/∂target")] {
        let d = f64::try_from((&x - &y).abs().max()).unwrap();
        let m = f64::try_from(y.abs().max()).unwrap();
        assert!(
            m > 0.0 && d < 1e-8 * m.max(1.0),
            "{what}: differ by {d} (scale {m})"
        );
    }
    (t1, g1)
}

#[test]
fn jto_reduces_the_targets_penetration_and_nan_samples_fail_alone() {
    let c = case();
    // A target pushed 3.5 cm down into the ball, fingers a third closed.
    let target = sunk_target(&c, 0.035, 0.3);
    let mut cfg = Config::default();
    cfg.planner.max_iters = 60;
    let planner = planner(&c, &cfg);
    let s = Tensor::from_slice(&[c.start.clone(), c.start.clone()].concat())
        .view([2, 51])
        .to_kind(Kind::Float);
    let mut t2 = [target.clone(), target.clone()].concat();
    t2[51 + 10] = f64::NAN;
    let t = Tensor::from_slice(&t2).view([2, 51]).to_kind(Kind::Float);
    let field = GridSdf::new(&[&c.grid, &c.grid], Device::Cpu, Kind::Float).unwrap();
    let plan = planner.plan(&field, &s, &t).unwrap();
    assert!(
        matches!(plan.status[1], Status::Failed(_)),
        "{:?}",
        plan.status[1]
    );
    assert!(
        !matches!(plan.status[0], Status::Failed(_)),
        "{:?}",
        plan.status[0]
    );
    // (summed penetration of every vertex, summed |sdf| of the attracted fingers), m.
    let depth = |pose: &Tensor| {
        let out = planner.hand(pose).unwrap();
        let d = field
            .lookup(&out.vertices.view([1, -1, 3]).repeat([2, 1, 1]))
            .unwrap()
            .get(0);
        let att = d
            .index_select(0, &planner.attraction)
            .abs()
            .sum(Kind::Float);
        (
            f64::try_from((-d).relu().sum(Kind::Float)).unwrap(),
            f64::try_from(att).unwrap(),
        )
    };
    let (before, att_before) = depth(&t.get(0));
    let (after, att_after) = depth(&plan.target.get(0));
    println!(
        "JTO: summed penetration {before:.4} → {after:.4} m, C_att {att_before:.4} → {att_after:.4} m"
    );
    assert!(after < 0.05 * before, "{before} → {after}");
    assert!(att_after < 0.5 * att_before, "{att_before} → {att_after}");
}

/// An HPoser network (untrained, seeded): enough to test the latent parameterisation's
/// mechanics; the trained prior's effect is measured on the benchmark.
fn prior(kind: Kind) -> hposer::Hposer {
    tch::manual_seed(11);
    let mut p = hposer::Hposer::new(5, 64, 0.1, tpgp_config::Activation::LeakyRelu, Device::Cpu);
    if kind == Kind::Double {
        p.vs.double();
    }
    p
}

/// The case's target with a half-closed fist, so that its fingers (and latent code)
/// differ from the start's.
fn half_fist_target(c: &Case) -> Vec<f64> {
    let mut target = c.target.clone();
    for (x, f) in target[6..].iter_mut().zip(mano::pose::fist(open_hand())) {
        *x = 0.5 * f;
    }
    target
}

/// The open hand's layer and the case's grid, both in f64.
fn in_f64(c: &Case) -> (HandLayer, GridSdf) {
    (
        HandLayer::new(open_hand(), Device::Cpu, Kind::Double, true).unwrap(),
        GridSdf::new(&[&c.grid], Device::Cpu, Kind::Double).unwrap(),
    )
}

/// [`planner`] on `layer` with the prior `hp`.
fn in_latent<'a>(
    c: &'a Case,
    cfg: &'a Config,
    layer: &'a HandLayer,
    hp: &'a hposer::Hposer,
) -> Planner<'a> {
    Planner {
        layer,
        prior: Some(hp),
        ..planner(c, cfg)
    }
}

fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
    f64::try_from((a - b).abs().max()).unwrap()
}

/// Plans `s` → `t` as slot 2 of a batch of four whose other rows are moved sideways by
/// up to 1 cm (dy), their target fingers by `bend` × dy radians, on the case's grid.
fn in_batch_of_four(
    pl: &Planner<'_>,
    c: &Case,
    s: &Tensor,
    t: &Tensor,
    bend: f64,
) -> tpgp_opt::Plan {
    let b = 4;
    let keep = Tensor::from_slice(&[1f32, 1., 0., 1.]).view([b, 1]);
    let dy = (Tensor::arange(b, (Kind::Float, Device::Cpu)).view([b, 1]) * 0.004 - 0.01) * &keep;
    let zeros = Tensor::zeros([b, 1], (Kind::Float, Device::Cpu));
    let off = Tensor::cat(&[&zeros, &dy, &zeros.repeat([1, 49])], 1);
    let fingers = Tensor::cat(&[zeros.repeat([1, 6]), (&dy * bend).repeat([1, 45])], 1);
    let grids: Vec<&GridData> = (0..b).map(|_| &c.grid).collect();
    pl.plan(
        &GridSdf::new(&grids, Device::Cpu, Kind::Float).unwrap(),
        &(s.repeat([b, 1]) + &off),
        &(t.repeat([b, 1]) + &off + fingers),
    )
    .unwrap()
}

#[test]
fn with_hposer_the_plan_is_latent_batch_invariant_and_ends_on_the_decoded_target() {
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.enabled = false;
    // Eq. 5 as printed: the ends are the prior's reconstructions.
    cfg.planner.exact_ends = false;
    cfg.planner.max_iters = 25;
    let hp = prior(Kind::Float);
    let mut pl = planner(&c, &cfg);
    pl.prior = Some(&hp);
    assert_eq!(pl.dim(), 11);
    let (s, t) = (row(&c.start), row(&c.target));
    let one = pl
        .plan(
            &GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap(),
            &s,
            &t,
        )
        .unwrap();
    assert_eq!(one.frames.size(), [1, cfg.planner.frames as i64 + 1, 51]);
    // Without JTO the end is the target's reconstruction D(E(θp)), the wrist exactly
    // the target's; the start is the start's reconstruction.
    let rec = tch::no_grad(|| pl.decode(&pl.encode(&t)));
    let last = one.frames.get(0).get(cfg.planner.frames as i64);
    // (Float: F(1) = 1 up to rounding, and the decoder amplifies it a little.)
    let d_end = max_diff(&last, &rec.get(0));
    assert!(d_end < 1e-4, "end differs from D(E(target)) by {d_end}");
    assert!(max_diff(&last.narrow(0, 0, 6), &t.get(0).narrow(0, 0, 6)) < 1e-6);
    let rs = tch::no_grad(|| pl.decode(&pl.encode(&s)));
    assert!(max_diff(&one.frames.get(0).get(0), &rs.get(0)) < 1e-4);
    // Every frame's finger pose is a decoder output: re-decoding the interpolated code
    // of a middle frame is what the plan holds (E∘D is not the identity, so compare
    // through the decoder's image: D(E(D(z))) ≈ D(z) is not assumed; instead check
    // that θp changes smoothly and stays finite).
    assert!(bool::try_from(one.frames.isfinite().all()).unwrap());
    // Alone and in a batch of 4 (slot 2), identical.
    let many = in_batch_of_four(&pl, &c, &s, &t, 0.0);
    assert!(max_diff(&many.frames.get(2), &one.frames.get(0)) < 1e-4);
    let (hm, ho) = (&many.history[2], &one.history[0]);
    assert_eq!(hm.len(), ho.len());
    assert!(
        hm.iter()
            .zip(ho)
            .all(|(x, y)| (x - y).abs() <= 1e-5 * y.abs().max(1e-3))
    );
}

#[test]
fn latent_trajectory_cost_has_the_finite_difference_gradient() {
    latent_gradient(RotationCentre::Wrist);
}

#[test]
fn latent_trajectory_cost_about_the_palm_has_the_finite_difference_gradient() {
    latent_gradient(RotationCentre::Palm);
}

fn latent_gradient(centre: RotationCentre) {
    // (a, l) → (θt, θg, Z) per frame → decoder → hand layer → grid SDF → C_traj, in f64.
    let c = case();
    let mut cfg = Config::default();
    cfg.planner.rotation_centre = centre;
    let (layer, field) = in_f64(&c);
    let hp = prior(Kind::Double);
    let pl = in_latent(&c, &cfg, &layer, &hp);
    // Both ends 3 cm lower than in `case`: the palm passes through the ball, so the
    // penetration term has a gradient.
    let row64 = |v: &[f64]| {
        let mut v = v.to_vec();
        v[2] -= 0.03;
        Tensor::from_slice(&v).view([1, 51])
    };
    // A half-closed fist at the target, so the latent codes of the ends differ too;
    // turned 40° about x, so that turning about the palm differs from the wrist.
    let mut target = half_fist_target(&c);
    target[3] += 40f64.to_radians();
    let (s, t) = (pl.encode(&row64(&c.start)), pl.encode(&row64(&target)));
    tch::manual_seed(5);
    let a = Tensor::randn([1, 11], (Kind::Double, Device::Cpu)) * 0.5 - 1.0;
    let l = Tensor::randn([1, 11], (Kind::Double, Device::Cpu)) * 0.5 - 1.0;
    let ag = a.detach().set_requires_grad(true);
    pl.trajectory_cost(&field, &s, &t, &ag, &l)
        .unwrap()
        .sum(Kind::Double)
        .backward();
    let g: Vec<f64> = Vec::try_from(ag.grad().flatten(0, -1)).unwrap();
    let base: Vec<f64> = Vec::try_from(a.flatten(0, -1)).unwrap();
    let cost = |v: &[f64]| {
        let a = Tensor::from_slice(v).view([1, 11]);
        f64::try_from(
            pl.trajectory_cost(&field, &s, &t, &a, &l)
                .unwrap()
                .sum(Kind::Double),
        )
        .unwrap()
    };
    let mut checked = 0;
    for k in 0..11 {
        let eps = 1e-6;
        let (mut up, mut dn) = (base.clone(), base.clone());
        up[k] += eps;
        dn[k] -= eps;
        let fd = (cost(&up) - cost(&dn)) / (2.0 * eps);
        assert!(
            (fd - g[k]).abs() <= 1e-5 * (1.0 + fd.abs()),
            "dim {k}: fd {fd} vs {}",
            g[k]
        );
        checked += usize::from(fd.abs() > 1e-9);
    }
    assert!(checked >= 3, "too few dimensions with a gradient to check");
}

#[test]
fn palmar_attraction_leaves_less_of_the_refined_hand_inside_than_whole_fingers() {
    // Whole fingers include their backs, which can never reach the surface: their pull
    // holds the front inside (each penetrating vertex resists with ω₀ + ω₁, each pulling
    // one adds ω₁). The palmar side can all lie on the surface at once.
    let c = case();
    let mut target = c.target.clone();
    target[2] -= 0.035;
    target[6..].copy_from_slice(&mano::pose::fist(open_hand()).map(|x| 0.3 * x));
    let t = row(&target);
    let s = row(&c.start);
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let refined = |set| {
        let mut cfg = Config::default();
        cfg.planner.max_iters = 60;
        cfg.jto.attraction = set;
        let p = planner(&c, &cfg);
        let plan = p.plan(&field, &s, &t).unwrap();
        let out = p.hand(&plan.target).unwrap();
        let d = field.lookup(&out.vertices.view([1, -1, 3])).unwrap();
        let inside = Vec::<f32>::try_from(d.flatten(0, -1))
            .unwrap()
            .iter()
            .filter(|&&x| x < 0.0)
            .count();
        (f64::try_from((-d).relu().sum(Kind::Float)).unwrap(), inside)
    };
    let (palmar, n_palmar) = refined(tpgp_config::AttractionSet::Palmar);
    let (fingers, n_fingers) = refined(tpgp_config::AttractionSet::Fingers);
    println!(
        "penetration palmar {palmar:.4} m ({n_palmar} vertices), fingers {fingers:.4} m ({n_fingers})"
    );
    assert!(
        palmar < 0.5 * fingers,
        "palmar {palmar} vs fingers {fingers}"
    );
    assert!(n_palmar < n_fingers);
}

#[test]
fn the_accelerating_and_decelerating_terms_start_from_their_own_logits() {
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.enabled = false;
    // One step of a vanishing rate: the plan is the starting (a, l)'s trajectory.
    cfg.planner.max_iters = 1;
    cfg.planner.lr = 1e-12;
    cfg.planner.init_logit = -2.0;
    cfg.planner.init_logit_accel = Some(-8.0);
    // Eq. 2–4 on every value (θt's straight line), as the formula below has it.
    cfg.planner.rotation_centre = RotationCentre::Wrist;
    cfg.planner.approach_bend = 0.0;
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let (s, t) = (row(&c.start), row(&c.target));
    let first = |cfg: &Config| -> Vec<f64> {
        let plan = planner(&c, cfg).plan(&field, &s, &t).unwrap();
        Vec::try_from(plan.frames.get(0).get(1).to_kind(Kind::Double)).unwrap()
    };
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    let x = 1.0 / cfg.planner.frames as f64;
    let (sa, sl) = (sig(-8.0), sig(-2.0));
    let f = sa * x.powf(0.1) + sl * x.powf(10.0) + (1.0 - sa - sl) * x;
    let got = first(&cfg);
    let mut checked = 0;
    for k in 0..51 {
        let delta = c.target[k] - c.start[k];
        if delta.abs() < 1e-3 {
            continue;
        }
        let want = c.start[k] + delta * f;
        assert!(
            (got[k] - want).abs() < 1e-3 * delta.abs(),
            "dim {k}: frame 1 at {} instead of {want}",
            got[k]
        );
        checked += 1;
    }
    assert!(checked >= 1, "no moving dimension");
    // With a starting where l does (S(a) = S(−2) ≈ 0.12), the first frame jumps ahead.
    cfg.planner.init_logit_accel = None;
    let jump = first(&cfg);
    let k = (0..51)
        .max_by(|&i, &j| {
            (c.target[i] - c.start[i])
                .abs()
                .total_cmp(&(c.target[j] - c.start[j]).abs())
        })
        .unwrap();
    let moved = |v: &[f64]| (v[k] - c.start[k]) / (c.target[k] - c.start[k]);
    assert!(
        moved(&jump) > 2.0 * moved(&got),
        "{} vs {}",
        moved(&jump),
        moved(&got)
    );
}

#[test]
fn exact_ends_start_at_the_start_and_end_at_the_target_not_their_reconstructions() {
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.enabled = false;
    cfg.planner.max_iters = 25;
    cfg.planner.exact_ends = true;
    // An untrained prior: its round trip misses θp by far, so the ends show it.
    let hp = prior(Kind::Float);
    let mut pl = planner(&c, &cfg);
    pl.prior = Some(&hp);
    let target = half_fist_target(&c);
    let (s, t) = (row(&c.start), row(&target));
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let one = pl.plan(&field, &s, &t).unwrap();
    let frames = one.frames.get(0);
    let last = frames.get(cfg.planner.frames as i64);
    let rec = tch::no_grad(|| pl.decode(&pl.encode(&t)));
    assert!(
        max_diff(&rec.get(0), &t.get(0)) > 0.05,
        "the prior must miss the target for the test to mean anything"
    );
    // (Float: the decoder sees the ends in batches of other shapes here than in the
    // residual, so they agree to rounding.)
    assert!(
        max_diff(&last, &t.get(0)) < 1e-4,
        "end {}",
        max_diff(&last, &t.get(0))
    );
    assert!(max_diff(&one.target.get(0), &t.get(0)) < 1e-4);
    let d0 = max_diff(&frames.get(0), &s.get(0));
    assert!(d0 < 1e-4, "start {d0}");
    // Between the ends the residual blends linearly: at x = 1/2, their mean.
    let ends = pl.ends(&s, &t).unwrap().expect("exact ends with a prior");
    let x = Tensor::from_slice(&[0.5f32]);
    let resid = ends.along(&x).get(0).get(0);
    let want = (ends.start.get(0) + ends.target.get(0)) * 0.5;
    assert!(max_diff(&resid, &want) < 1e-6);
    // Without exact ends the same plan starts at the start's reconstruction.
    cfg.planner.exact_ends = false;
    let mut eq5 = planner(&c, &cfg);
    eq5.prior = Some(&hp);
    assert!(eq5.ends(&s, &t).unwrap().is_none());
    let plain = eq5.plan(&field, &s, &t).unwrap();
    let rs = tch::no_grad(|| eq5.decode(&eq5.encode(&s)));
    assert!(max_diff(&plain.frames.get(0).get(0), &rs.get(0)) < 1e-4);
    assert!(max_diff(&plain.frames.get(0).get(0), &s.get(0)) > 0.05);
    // Alone and in a batch of 4 whose samples stop at different iterations (rows drop
    // out, and their residuals with them), identical.
    cfg.planner.exact_ends = true;
    let mut pl = planner(&c, &cfg);
    pl.prior = Some(&hp);
    // The other rows' fingers differ too, so a row given another's residual would show.
    let many = in_batch_of_four(&pl, &c, &s, &t, 20.0);
    // (Float rounding differs between batch shapes and an untrained decoder amplifies
    // it over the iterations; a mixed-up row would be off by centimetres.)
    let d = max_diff(&many.frames.get(2), &one.frames.get(0));
    assert!(
        d < 5e-4,
        "batch {d}; iterations {} vs {}",
        many.history[2].len(),
        one.history[0].len()
    );
    assert_eq!(many.history[2].len(), one.history[0].len());
}

#[test]
fn the_clearance_margin_is_the_object_grown_by_it_before_the_ramp() {
    // With the ramp one frame long, every frame the trajectory step moves (0..T−1) has
    // the full margin: C_traj with clearance c equals the paper's C_traj on the signed
    // distance field lowered by c everywhere (the object grown by c).
    let c = case();
    let mut cfg = Config::default();
    cfg.planner.clearance = 0.0; // the paper's C_ptr
    let frames = cfg.planner.frames;
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Double).unwrap();
    let mut grown = c.grid.clone();
    let margin = 0.015;
    for v in &mut grown.values {
        *v -= margin as f32;
    }
    let grown = GridSdf::new(&[&grown], Device::Cpu, Kind::Double).unwrap();
    let (s, t) = (row64(&c.start), row64(&c.target));
    let a = Tensor::full([1, 51], -3.0, (Kind::Double, Device::Cpu));
    let l = Tensor::full([1, 51], -1.0, (Kind::Double, Device::Cpu));
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, true).unwrap();
    let cost = |cfg: &Config, field: &GridSdf| {
        let pl = Planner {
            layer: &layer,
            ..planner(&c, cfg)
        };
        f64::try_from(
            pl.trajectory_cost(field, &s, &t, &a, &l)
                .unwrap()
                .sum(Kind::Double),
        )
        .unwrap()
    };
    let paper = cost(&cfg, &field);
    let on_grown = cost(&cfg, &grown);
    cfg.planner.clearance = margin;
    cfg.planner.clearance_ramp = 1.0 / frames as f64;
    let with_margin = cost(&cfg, &field);
    println!(
        "C_traj: paper {paper:.4}, with clearance {with_margin:.4}, on the grown field {on_grown:.4}"
    );
    assert!(with_margin > paper + 1e-3, "{with_margin} vs {paper}");
    assert!(
        (with_margin - on_grown).abs() < 1e-6 * on_grown.max(1.0),
        "{with_margin} vs {on_grown}"
    );
}

#[test]
fn preshaping_opens_each_finger_joint_on_the_way_in_and_keeps_both_ends() {
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.enabled = false;
    // No iteration: both plans keep the initial (a, l), so they differ by the opening only.
    cfg.planner.max_iters = 0;
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let target = half_fist_target(&c);
    let (s, t) = (row(&c.start), row(&target));
    let plain = planner(&c, &cfg)
        .plan(&field, &s, &t)
        .unwrap()
        .frames
        .get(0);
    cfg.planner.preshape_open_deg = 20.0;
    let mut pl = planner(&c, &cfg);
    pl.preshape = tpgp_opt::Preshape::new(open_hand(), &cfg.planner);
    let opened = pl.plan(&field, &s, &t).unwrap().frames.get(0);
    let n = cfg.planner.frames as i64;
    for k in [0, n] {
        assert!(max_diff(&opened.get(k), &plain.get(k)) < 1e-6, "frame {k}");
    }
    // The weight: nothing before half-way, all of it at 80 %, none at the end.
    let x = Tensor::from_slice(&[0.0f64, 0.5, 0.65, 0.8, 0.9, 1.0]);
    let w: Vec<f64> =
        Vec::try_from(tpgp_opt::preshape_weight(&x, cfg.planner.preshape_knots)).unwrap();
    for (got, want) in w.iter().zip([0.0, 0.0, 0.5, 1.0, 0.5, 0.0]) {
        assert!((got - want).abs() < 1e-12, "weight {w:?}");
    }
    // At the frame of 80 % every finger joint is the target's turned back 20° about its
    // rest flexion axis: R(θ)ᵀ R(θ + δ) = R(−20° · axis).
    let k = (0.8 * n as f64).round() as i64;
    assert!(
        (k as f64 / n as f64 - 0.8).abs() < 1e-12,
        "{n} frames put no frame at 0.8"
    );
    let delta: Vec<f64> =
        Vec::try_from((opened.get(k) - plain.get(k)).to_kind(Kind::Double)).unwrap();
    let frames = open_hand().rest_frames();
    for (j, f) in frames.iter().enumerate() {
        let q: [f64; 3] = std::array::from_fn(|i| target[6 + 3 * j + i]);
        let d: [f64; 3] = std::array::from_fn(|i| delta[6 + 3 * j + i]);
        let (r0, r1) = (
            mano::rotation_matrix(q),
            mano::rotation_matrix([0, 1, 2].map(|i| q[i] + d[i])),
        );
        let rel: [[f64; 3]; 3] = std::array::from_fn(|a| {
            std::array::from_fn(|b| (0..3).map(|m| r0[m][a] * r1[m][b]).sum())
        });
        let aa = mano::axis_angle(rel);
        for i in 0..3 {
            let want = -f.flexion_axis[i] * 20f64.to_radians();
            // (Float frames: the opening went through single precision.)
            assert!((aa[i] - want).abs() < 1e-4, "joint {j}: {aa:?}");
        }
    }
    // Before half-way the opening is not there.
    let early = (0.4 * n as f64).floor() as i64;
    assert!(max_diff(&opened.get(early), &plain.get(early)) < 1e-6);
}

#[test]
fn the_finger_path_fit_keeps_polynomials_of_its_degree_and_the_ends_and_smooths_the_rest() {
    let n = 40;
    let fit = tpgp_opt::finger_path_fit(n, 5);
    let x: Vec<f64> = (0..=n).map(|i| i as f64 / n as f64).collect();
    let col = |f: &dyn Fn(f64) -> f64| {
        Tensor::from_slice(&x.iter().map(|&v| f(v)).collect::<Vec<_>>()).view([-1, 1])
    };
    let apply = |p: &Tensor| -> Vec<f64> { Vec::try_from(fit.matmul(p).view([-1])).unwrap() };
    // A quintic is its own fit.
    let quintic = |v: f64| 0.3 - 1.2 * v + 2.0 * v.powi(3) - 0.7 * v.powi(5);
    for (got, &v) in apply(&col(&quintic)).iter().zip(&x) {
        assert!((got - quintic(v)).abs() < 1e-9, "at {v}: {got}");
    }
    // A kinked path keeps its ends, and its third difference shrinks.
    let kinked = |v: f64| {
        if v < 0.1 {
            5.0 * v
        } else {
            0.5 + 0.2 * (v - 0.1)
        }
    };
    let smooth = apply(&col(&kinked));
    assert!((smooth[0] - kinked(0.0)).abs() < 1e-12);
    assert!((smooth[n] - kinked(1.0)).abs() < 1e-12);
    let jerk = |p: &[f64]| {
        p.windows(4)
            .map(|w| (w[3] - 3.0 * w[2] + 3.0 * w[1] - w[0]).abs())
            .fold(0.0, f64::max)
    };
    let raw: Vec<f64> = x.iter().map(|&v| kinked(v)).collect();
    assert!(
        jerk(&smooth) < 0.05 * jerk(&raw),
        "{} vs {}",
        jerk(&smooth),
        jerk(&raw)
    );
    // A projection: fitting twice is fitting once.
    let twice = fit.matmul(&fit);
    let d = f64::try_from((&twice - &fit).abs().max()).unwrap();
    assert!(d < 1e-9, "{d}");
}

#[test]
fn with_the_finger_path_degree_the_planned_fingers_follow_a_polynomial_in_time() {
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.enabled = false;
    cfg.planner.max_iters = 5;
    cfg.planner.finger_path_degree = 0;
    let hp = prior(Kind::Float);
    let target = half_fist_target(&c);
    let (s, t) = (row(&c.start), row(&target));
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let fit = tpgp_opt::finger_path_fit(cfg.planner.frames, 5).to_kind(Kind::Float);
    // How far the planned θp is from its own quintic fit.
    let off_fit = |cfg: &Config| {
        let mut pl = planner(&c, cfg);
        pl.prior = Some(&hp);
        let frames = pl.plan(&field, &s, &t).unwrap().frames;
        let theta = frames.narrow(-1, 6, 45);
        assert!(
            max_diff(&frames.get(0).get(0), &s.get(0)) < 1e-4,
            "start kept"
        );
        max_diff(&fit.matmul(&theta), &theta)
    };
    let plain = off_fit(&cfg);
    cfg.planner.finger_path_degree = 5;
    // (The exact ends' residual is linear in time: the fit keeps it.)
    let fitted = off_fit(&cfg);
    assert!(
        plain > 1e-2,
        "the untrained decoder's path must be curved: {plain}"
    );
    assert!(fitted < 1e-5, "{fitted}");
}

#[test]
fn with_latent_finger_timing_the_fingers_progress_along_their_chord_as_the_code_does() {
    let c = case();
    let mut cfg = Config::default();
    cfg.planner.finger_path_degree = 0;
    let hp = prior(Kind::Double);
    let (s, t) = (row64(&c.start), row64(&half_fist_target(&c)));
    let frames = cfg.planner.frames;
    // A latent path on five clocks: code k at x^(k + 1) / (its share of the way).
    let x: Vec<f64> = (0..=frames).map(|i| i as f64 / frames as f64).collect();
    let path = |pl: &Planner| {
        let (z0, z1) = (pl.encode(&s), pl.encode(&t));
        let rows: Vec<Tensor> = x
            .iter()
            .map(|&xi| {
                let w: Vec<f64> = (0..11)
                    .map(|k| if k < 6 { xi } else { xi.powi(k - 4) })
                    .collect();
                let w = Tensor::from_slice(&w).view([1, 11]);
                &z0 + (&z1 - &z0) * w
            })
            .collect();
        Tensor::stack(&rows, 1)
    };
    // Per frame: θp's progress along its chord and the part of it off the chord, and
    // the code's progress along its own chord, in f64 from the values.
    let measure = |f: &Tensor, p: &Tensor| {
        let v = |t: &Tensor| -> Vec<Vec<f64>> {
            let t = t.squeeze_dim(0);
            (0..t.size()[0])
                .map(|i| Vec::try_from(t.get(i)).unwrap())
                .collect()
        };
        let (th, z) = (v(&p.narrow(-1, 6, 45)), v(&f.narrow(-1, 6, 5)));
        let along = |r: &[Vec<f64>], i: usize| {
            let (a, b) = (&r[0], &r[r.len() - 1]);
            let d: Vec<f64> = b.iter().zip(a).map(|(b, a)| b - a).collect();
            let num: f64 = r[i]
                .iter()
                .zip(a)
                .zip(&d)
                .map(|((x, a), d)| (x - a) * d)
                .sum();
            let c = num / d.iter().map(|d| d * d).sum::<f64>();
            let off: Vec<f64> = (0..r[i].len()).map(|k| r[i][k] - a[k] - c * d[k]).collect();
            (c, off)
        };
        (0..th.len())
            .map(|i| (along(&th, i).0, along(&z, i).0, along(&th, i).1))
            .collect::<Vec<_>>()
    };
    let run = |cfg: &Config| {
        let mut pl = planner(&c, cfg);
        pl.prior = Some(&hp);
        let f = path(&pl);
        let p = pl.hand_params(&f, None);
        (f, p)
    };
    let (f, decoded) = run(&cfg);
    cfg.planner.finger_timing = FingerTiming::Latent;
    let (_, timed) = run(&cfg);
    let (before, after) = (measure(&f, &decoded), measure(&f, &timed));
    let lag = before
        .iter()
        .map(|(c, q, _)| (c - q).abs())
        .fold(0.0, f64::max);
    assert!(
        lag > 0.05,
        "the decoded fingers must run off the code's clock: {lag}"
    );
    for (i, ((_, _, off0), (c1, q, off1))) in before.iter().zip(&after).enumerate() {
        assert!(
            (c1 - q).abs() < 1e-9,
            "frame {i}: progress {c1} against the code's {q}"
        );
        let moved = off0
            .iter()
            .zip(off1)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            moved < 1e-9,
            "frame {i}: the path's shape off the chord moved {moved}"
        );
    }
    // Both ends and the wrist as decoded.
    let last = frames as i64;
    for i in [0, last] {
        assert!(max_diff(&timed.get(0).get(i), &decoded.get(0).get(i)) < 1e-12);
    }
    assert!(max_diff(&timed.narrow(-1, 0, 6), &decoded.narrow(-1, 0, 6)) < 1e-12);
}

#[test]
fn turning_about_the_palm_moves_the_palm_centre_on_the_line_and_keeps_both_ends() {
    let c = case();
    let mut cfg = Config::default();
    cfg.planner.approach_bend = 0.0;
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, true).unwrap();
    let x = tpgp_opt::mapping::times(cfg.planner.frames, Kind::Double, Device::Cpu);
    // The target turned 60° about a tilted axis from the start's orientation.
    let mut target = c.target.to_vec();
    let axis = [0.6f64, -0.48, 0.64];
    for k in 0..3 {
        target[3 + k] = c.start[3 + k] + 60f64.to_radians() * axis[k];
    }
    let (s, t) = (row64(&c.start), row64(&target));
    // One (a, l) for every value, so every value follows the same F(x).
    let a = Tensor::full([1, 51], -1.0, (Kind::Double, Device::Cpu));
    let l = Tensor::full([1, 51], -2.0, (Kind::Double, Device::Cpu));
    let shape = (&cfg.planner).into();
    let fx: Vec<f64> = Vec::try_from(
        tpgp_opt::mapping::mapping(&x, &a.narrow(1, 0, 1), &l.narrow(1, 0, 1), shape)
            .flatten(0, -1),
    )
    .unwrap();
    // (max distance of the palm centre from P0 + F(x)·(P1 − P0), frames) per centre.
    let mut off_line = Vec::new();
    for centre in [RotationCentre::Wrist, RotationCentre::Palm] {
        cfg.planner.rotation_centre = centre;
        let n = cfg.planner.frames as i64;
        let (palm, _) = palm_along_path(&c, &layer, &cfg, &s, &t, &a, &l);
        let p: Vec<f64> = Vec::try_from(palm.flatten(0, -1)).unwrap();
        let p: Vec<[f64; 3]> = p.chunks(3).map(|v| [v[0], v[1], v[2]]).collect();
        let (p0, p1) = (p[0], p[n as usize]);
        let worst = p
            .iter()
            .zip(&fx)
            .map(|(q, &w)| {
                let d: [f64; 3] = std::array::from_fn(|k| q[k] - p0[k] - w * (p1[k] - p0[k]));
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            })
            .fold(0.0, f64::max);
        off_line.push(worst);
    }
    // About the wrist the palm swings centimetres off the line; about itself it stays on.
    assert!(
        off_line[0] > 0.003,
        "wrist: palm off the line by {} m",
        off_line[0]
    );
    assert!(
        off_line[1] < 1e-9,
        "palm: palm off the line by {} m",
        off_line[1]
    );
}

/// The palm centres and normals (`[T + 1, 3]` each) along `Planner::path` under `cfg`
/// from `s` to `t` (`[1, 51]`), having checked that the path keeps both ends.
fn palm_along_path(
    c: &Case,
    layer: &HandLayer,
    cfg: &Config,
    s: &Tensor,
    t: &Tensor,
    a: &Tensor,
    l: &Tensor,
) -> (Tensor, Tensor) {
    let pl = Planner {
        layer,
        ..planner(c, cfg)
    };
    let x = tpgp_opt::mapping::times(cfg.planner.frames, Kind::Double, Device::Cpu);
    let f = pl.path(s, t, a, l, &x).get(0);
    let n = cfg.planner.frames as i64;
    let what = format!("{:?}", cfg.planner);
    assert!(max_diff(&f.get(0), &s.get(0)) < 1e-12, "{what}: start");
    assert!(max_diff(&f.get(n), &t.get(0)) < 1e-12, "{what}: end");
    HandLayer::palm(&pl.hand(&f).unwrap().joints)
}

#[test]
fn a_bent_approach_arrives_along_the_targets_palm_normal_and_keeps_both_ends() {
    let c = case();
    let mut cfg = Config::default();
    cfg.planner.rotation_centre = RotationCentre::Palm;
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, true).unwrap();
    let (s, t) = (row64(&c.start), row64(&c.target));
    let a = Tensor::full([1, 51], -4.0, (Kind::Double, Device::Cpu));
    let n = cfg.planner.frames as i64;
    // cos(last step of the palm centre, the target's palm normal) and the path's length.
    let mut arrival = Vec::new();
    for bend in [0.0, 0.5] {
        cfg.planner.approach_bend = bend;
        let (palm, normal) = palm_along_path(&c, &layer, &cfg, &s, &t, &a, &a);
        let step = palm.get(n) - palm.get(n - 1);
        let cos = f64::try_from(
            (&step * normal.get(n)).sum(Kind::Double)
                / step.norm_scalaropt_dim(2, [0], false).squeeze(),
        )
        .unwrap();
        let steps = palm.narrow(0, 1, n) - palm.narrow(0, 0, n);
        let length =
            f64::try_from(steps.norm_scalaropt_dim(2, [1], false).sum(Kind::Double)).unwrap();
        arrival.push((cos, length));
    }
    let ((c0, l0), (c1, l1)) = (arrival[0], arrival[1]);
    assert!(
        c1 > 0.999,
        "bent: last step at acos {c1} from the palm normal"
    );
    assert!(
        c1 > c0 + 0.01,
        "straight {c0} vs bent {c1}: the bend did not turn the arrival"
    );
    assert!(
        l1 > l0,
        "the bent path ({l1} m) must be longer than the straight one ({l0} m)"
    );
}

/// A config under which every value runs on its own F with the translation on a
/// straight line, the frames' times x, and logits a = l = −30 (S ≈ 0: F(x) = x at the
/// uniform time base).
fn straight_paths() -> (Config, Tensor, Tensor) {
    let mut cfg = Config::default();
    cfg.planner.rotation_centre = RotationCentre::Wrist;
    cfg.planner.approach_bend = 0.0;
    let x = tpgp_opt::mapping::times(cfg.planner.frames, Kind::Double, Device::Cpu);
    let a = Tensor::full([1, 51], -30.0, (Kind::Double, Device::Cpu));
    (cfg, x, a)
}

/// A `[1, 51]` f64 pose.
fn row64(v: &[f64]) -> Tensor {
    Tensor::from_slice(v).view([1, 51])
}

#[test]
fn each_time_base_moves_the_first_and_last_steps_by_its_own_share() {
    let c = case();
    let (mut cfg, x, a) = straight_paths();
    let (s, t) = (row64(&c.start), row64(&c.target));
    let n = cfg.planner.frames as i64;
    let total = max_diff(&t, &s);
    for base in [TimeBase::Uniform, TimeBase::MinJerk, TimeBase::EaseOut] {
        cfg.planner.time_base = base;
        let pl = planner(&c, &cfg);
        let f = pl.path(&s, &t, &a, &a, &x).get(0);
        assert!(max_diff(&f.get(0), &s.get(0)) < 1e-12, "{base:?}: start");
        assert!(max_diff(&f.get(n), &t.get(0)) < 1e-12, "{base:?}: end");
        // S(a) = S(l) ≈ 0: F is its argument, x itself or s(x) = 10x³ − 15x⁴ + 6x⁵.
        let (first, last) = (
            max_diff(&f.get(1), &f.get(0)),
            max_diff(&f.get(n), &f.get(n - 1)),
        );
        let h = 1.0 / n as f64;
        let s = |x: f64| match base {
            TimeBase::Uniform => x,
            TimeBase::MinJerk => x * x * x * (6.0 * x * x - 15.0 * x + 10.0),
            TimeBase::EaseOut => 1.0 - (1.0 - x) * (1.0 - x),
        };
        for (step, want, end) in [(first, s(h), "first"), (last, 1.0 - s(1.0 - h), "last")] {
            assert!(
                (step - want * total).abs() < 1e-9,
                "{base:?}: {end} step {step} vs {}",
                want * total
            );
        }
    }
}

#[test]
fn the_stay_term_in_pose_space_measures_decoded_radians_and_is_zero_at_the_input() {
    // With HPoser, `jto.stay_space = "pose"`: ω2·‖P − P̂‖ over (θt, θg, θp) with θp
    // decoded and the target's exact-ends residual added, so the input target itself
    // stays at zero and a moved latent code costs the hand-parameter distance it makes.
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.stay_space = tpgp_config::StaySpace::Pose;
    // Only the stay term: no penetration or attraction weight.
    cfg.jto.omega = [0.0, 0.0, 1.0];
    let (layer, field) = in_f64(&c);
    let hp = prior(Kind::Double);
    let pl = in_latent(&c, &cfg, &layer, &hp);
    let (s, t) = (row64(&c.start), row64(&half_fist_target(&c)));
    let ends = pl.ends(&s, &t).unwrap();
    let (zs, zt) = (pl.encode(&s), pl.encode(&t));
    let stay = pl.stay_reference(&zt, &t);
    assert_eq!(stay.size(), [1, 51]);
    let a = Tensor::full([1, 11], -4.0, (Kind::Double, Device::Cpu));
    // The grasp cost (here the stay term alone) of target `r` staying near `stay`.
    let stay_cost = |pl: &Planner, r: &Tensor, stay: &Tensor| {
        let (_, g) = pl
            .joint_costs(
                &field,
                &zs,
                r,
                stay,
                &a,
                &a,
                true,
                ends.as_ref(),
                GraspTerms::default(),
                None,
            )
            .unwrap();
        f64::try_from(g.unwrap().sum(Kind::Double)).unwrap()
    };
    let at_input = stay_cost(&pl, &zt, &stay);
    assert!(at_input < 1e-5, "stay term at the input target: {at_input}");
    // Move the latent code and the translation: the term is the distance of the hand
    // parameters, computed here independently through the decoder.
    let dz = Tensor::cat(
        &[
            Tensor::from_slice(&[0.01, 0.0, -0.02, 0.0, 0.0, 0.0]).view([1, 6]),
            Tensor::full([1, 5], 0.3, (Kind::Double, Device::Cpu)),
        ],
        1,
    );
    let moved = &zt + dz;
    let e = ends.as_ref().unwrap();
    let theta = |z: &Tensor| pl.decode(z).narrow(1, 6, 45) + &e.target;
    let want = Tensor::cat(
        &[
            moved.narrow(1, 0, 6) - t.narrow(1, 0, 6),
            theta(&moved) - t.narrow(1, 6, 45),
        ],
        1,
    )
    .norm();
    let got = stay_cost(&pl, &moved, &stay);
    let want = f64::try_from(want).unwrap();
    assert!((got - want).abs() < 1e-9 * want.max(1.0), "{got} vs {want}");
    // In the planning space the same move costs its latent length instead.
    let mut planning = cfg.clone();
    planning.jto.stay_space = tpgp_config::StaySpace::Planning;
    let pp = Planner {
        jto: &planning.jto,
        ..Planner {
            layer: &layer,
            prior: Some(&hp),
            ..planner(&c, &planning)
        }
    };
    let latent = stay_cost(&pp, &moved, &zt);
    let dz_len = (0.01f64.powi(2) + 0.02f64.powi(2) + 5.0 * 0.09).sqrt();
    assert!((latent - dz_len).abs() < 1e-9, "{latent} vs {dz_len}");
    assert!((latent - got).abs() > 1e-3, "the two spaces should differ");
}

#[test]
fn jto_alone_with_a_prior_optimises_the_grasp_it_returns() {
    // As a grasp refiner in HPoser's latent space, JTO adds the input's round-trip error
    // back to the decoded θp of what it returns; each step's cost must be that grasp's
    // too. One step is Adam's first (lr times the step factor against the gradient's
    // sign), so it is recomputed here through libtorch's hand layer in θ: the gradient
    // of C_grasp at θ(z) = clamp(D(z) + miss), the stay term off.
    use tpgp_opt::GraspRefiner;
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.iters = 1;
    cfg.jto.omega = [100.0, 20.0, 0.0];
    let (layer, field) = in_f64(&c);
    let hp = prior(Kind::Double);
    let pl = in_latent(&c, &cfg, &layer, &hp);
    let theta_space = Planner {
        layer: &layer,
        ..planner(&c, &cfg)
    };
    let t = row64(&sunk_target(&c, 0.01, 0.5));
    let got = pl.refine(&field, &t).unwrap().target;

    let z0 = pl.encode(&t).detach();
    let miss = (t.narrow(1, 6, 45) - pl.decode(&z0).narrow(1, 6, 45)).unsqueeze(1);
    assert!(
        f64::try_from(miss.abs().max()).unwrap() > 0.1,
        "the untrained prior must miss the target for the test to mean anything"
    );
    let theta = |z: &Tensor, r: Option<&Tensor>| pl.hand_params(&z.unsqueeze(1), r).squeeze_dim(1);
    // ∂C_grasp(θ(z))/∂z at z0, with or without the residual.
    let gradient = |r: Option<&Tensor>| {
        let z = z0.copy().set_requires_grad(true);
        let th = theta(&z, r);
        let cost = theta_space
            .grasp_cost(&field, &th, &th.detach(), None)
            .unwrap();
        cost.sum(Kind::Double).backward();
        z.grad()
    };
    let g = gradient(Some(&miss));
    let mut w = vec![1.0; 11];
    w[..3].fill(cfg.jto.translation_step);
    let w = Tensor::from_slice(&w).view([1, 11]);
    let z1 = &z0 - (&g / (g.abs() + 1e-8)) * w * cfg.planner.lr;
    let want = tch::no_grad(|| theta(&z1, Some(&miss)));
    let d = max_diff(&got, &want);
    assert!(
        d < 1e-9,
        "refined grasp differs from the step on its own cost by {d}"
    );
    // And it is not the step on the prior's reconstruction alone.
    let g_old = gradient(None);
    let flips = f64::try_from(g.sign().ne_tensor(&g_old.sign()).sum(Kind::Double)).unwrap();
    assert!(
        flips > 0.0,
        "the residual must change the step for the test to mean anything"
    );
}

#[test]
fn the_plan_returned_is_the_one_its_last_recorded_cost_was_evaluated_at() {
    // Without JTO, HPoser and pre-shaping the frames are the planning space itself, so
    // the trajectory cost of the returned frames can be recomputed from them (C_reg is
    // zero near the straight line): it must equal the last cost in the history, not the
    // cost of one more optimiser step.
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.enabled = false;
    for iters in [7, cfg.planner.max_iters] {
        cfg.planner.max_iters = iters;
        let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
        let pl = planner(&c, &cfg);
        let plan = pl.plan(&field, &row(&c.start), &row(&c.target)).unwrap();
        let (ptr, dir) = pl.frame_costs(&field, &plan.frames).unwrap();
        let t = cfg.planner.frames as i64;
        let cost = tpgp_opt::costs::frame_means(&ptr, &dir, cfg.planner.gamma, 0, t);
        let cost = f64::try_from(cost.sum(Kind::Double)).unwrap();
        let last = *plan.history[0].last().unwrap();
        println!(
            "{iters} iterations ({:?}): last {last}, recomputed {cost}",
            plan.status[0]
        );
        assert!(
            (cost - last).abs() <= 1e-5 * last.abs().max(1e-3),
            "{iters} iterations: last recorded {last}, returned plan's {cost}"
        );
    }
}

#[test]
fn c_obj_points_lie_on_the_object_near_the_target_and_jto_pushes_them_out_of_the_hand() {
    let c = case();
    // The JTO test's target, 3.5 cm down into the ball; a second one 20 cm above it,
    // whose hand is nowhere near the ball.
    let target = sunk_target(&c, 0.035, 0.3);
    let mut far = target.clone();
    far[2] += 0.2;
    let t = Tensor::from_slice(&[target.clone(), far].concat())
        .view([2, 51])
        .to_kind(Kind::Float);
    let field = GridSdf::new(&[&c.grid, &c.grid], Device::Cpu, Kind::Float).unwrap();
    let mut cfg = Config::default();
    assert!(
        planner(&c, &cfg)
            .object_points(&field, &t)
            .unwrap()
            .is_none()
    );
    cfg.jto.object_penetration = 100.0;
    let p = planner(&c, &cfg);
    let pts = p.object_points(&field, &t).unwrap().unwrap();
    let v = p.hand(&t).unwrap().vertices;
    let (pv, vv) = (
        Vec::<f64>::try_from(pts.get(0).to_kind(Kind::Double).flatten(0, -1)).unwrap(),
        Vec::<f64>::try_from(v.get(0).to_kind(Kind::Double).flatten(0, -1)).unwrap(),
    );
    let padded = |q: &[f64]| q.iter().all(|&x| x == 1e3);
    let real: Vec<&[f64]> = pv.chunks(3).filter(|q| !padded(q)).collect();
    assert!(real.len() > 100, "{} points", real.len());
    let exact = sdf::ExactSdf::new(&c.ball, "ball").unwrap();
    for q in &real {
        let d = exact.distance([q[0], q[1], q[2]]);
        assert!(d.abs() < 5e-4, "{q:?}: {d} m off the ball");
        let near = vv
            .chunks(3)
            .map(|w| (0..3).map(|k| (w[k] - q[k]).powi(2)).sum::<f64>().sqrt())
            .fold(f64::INFINITY, f64::min);
        assert!(
            near < tpgp_opt::planner::OBJECT_REGION + 1e-6,
            "{q:?}: {near} m from the hand"
        );
    }
    // The far hand has none: its row is all padding.
    let second = Vec::<f64>::try_from(pts.get(1).flatten(0, -1).to_kind(Kind::Double)).unwrap();
    assert!(padded(&second));
    // C_grasp with the points is C_grasp without them plus ω_obj·C_obj.
    let with = p.grasp_cost(&field, &t, &t, Some(&pts)).unwrap();
    let without = p.grasp_cost(&field, &t, &t, None).unwrap();
    let c_obj = tpgp_opt::costs::object_penetration(&pts, &v, &c.layer.vertex_normals(&v)) * 100.0;
    let gap = f64::try_from((&with - &without - &c_obj).abs().max()).unwrap();
    assert!(gap < 1e-3, "{gap}");
    let before = f64::try_from(c_obj.get(0)).unwrap() / 100.0;
    assert!(
        before > 0.05,
        "the pushed-in target holds the ball's points: {before}"
    );
    // JTO with the term leaves almost none of the ball's surface inside the hand.
    cfg.planner.max_iters = 60;
    let s = Tensor::from_slice(&[c.start.clone(), c.start.clone()].concat())
        .view([2, 51])
        .to_kind(Kind::Float);
    let left = |cfg: &Config| {
        let p = planner(&c, cfg);
        let plan = p.plan(&field, &s, &t).unwrap();
        let w = p.hand(&plan.target).unwrap().vertices;
        f64::try_from(
            tpgp_opt::costs::object_penetration(&pts, &w, &c.layer.vertex_normals(&w)).get(0),
        )
        .unwrap()
    };
    let after = left(&cfg);
    cfg.jto.object_penetration = 0.0;
    let paper = left(&cfg);
    println!(
        "C_obj of the pushed-in target {before:.4} → {after:.4} m after JTO ({paper:.4} without the term)"
    );
    assert!(after < 0.05 * before, "{before} → {after}");
    // The paper's C_grasp, on the hand's vertices only, leaves ten times as much.
    assert!(
        after < 0.3 * paper,
        "{after} with the term, {paper} without"
    );
}

#[test]
fn multi_start_keeps_per_sample_the_plan_whose_approach_penetrates_least() {
    use tpgp_opt::{MultiStart, TrajectoryPlanner};
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.enabled = false;
    cfg.planner.max_iters = 15;
    // Two problems: the case's, and the same one with the ball moved 50 cm away, where no
    // bend penetrates and the tie keeps the first.
    let mut far = c.ball.clone();
    for v in &mut far.vertices {
        v[0] += 0.5;
    }
    let far_grid = GridData::sample(
        &sdf::ExactSdf::new(&far, "far ball").unwrap(),
        0.01,
        0.05,
        None,
    )
    .unwrap();
    let s = Tensor::cat(&[row(&c.start), row(&c.start)], 0);
    let t = Tensor::cat(&[row(&c.target), row(&c.target)], 0);
    let field = GridSdf::new(&[&c.grid, &far_grid], Device::Cpu, Kind::Float).unwrap();
    let bends = [0.5, 0.0, 1.0];
    let configs: Vec<Config> = bends
        .iter()
        .map(|&b| {
            let mut k = cfg.clone();
            k.planner.approach_bend = b;
            k
        })
        .collect();
    let singles: Vec<_> = configs
        .iter()
        .map(|k| {
            let p = planner(&c, k);
            let plan = p.plan(&field, &s, &t).unwrap();
            let score = p.approach_penetration(&field, &plan.frames).unwrap();
            (plan, score)
        })
        .collect();
    // The score is the paper's C_ptr over the approach frames: check it against the
    // exact SDF of the ball on the straight line, which sweeps through it.
    let p0 = planner(&c, &configs[0]);
    let line = p0.linear(&s, &t);
    let score = p0.approach_penetration(&field, &line).unwrap();
    let exact = sdf::ExactSdf::new(&c.ball, "ball").unwrap();
    let v: Vec<f64> = Vec::try_from(
        p0.hand(&line)
            .unwrap()
            .vertices
            .get(0)
            .to_kind(Kind::Double)
            .flatten(0, -1),
    )
    .unwrap();
    let nv = open_hand().num_vertices();
    let frames = cfg.planner.frames;
    let want: f64 = v
        .chunks(3 * nv)
        .take(frames)
        .map(|f| {
            let pts: Vec<[f64; 3]> = f.chunks(3).map(|q| [q[0], q[1], q[2]]).collect();
            exact
                .distance_many(&pts)
                .iter()
                .map(|d| (-d).max(0.0))
                .sum::<f64>()
        })
        .sum::<f64>()
        / frames as f64;
    assert!(
        want > 0.05,
        "the straight line must sweep through the ball ({want} m)"
    );
    assert!(
        (score[0] - want).abs() < 0.05 * want,
        "approach C_ptr {} vs the exact SDF's {want}",
        score[0]
    );
    let multi = MultiStart {
        planners: configs.iter().map(|k| planner(&c, k)).collect(),
        probes: Vec::new(),
    };
    let plan = multi.plan_batch(&field, &s, &t).unwrap();
    for i in 0..2 {
        let best = (0..bends.len())
            .min_by(|&a, &b| singles[a].1[i].total_cmp(&singles[b].1[i]))
            .unwrap();
        let (kept, scores) = &singles[best];
        assert!(
            max_diff(&plan.frames.get(i as i64), &kept.frames.get(i as i64)) == 0.0,
            "sample {i}: not the plan of bend {} (scores {:?})",
            bends[best],
            singles.iter().map(|s| s.1[i]).collect::<Vec<_>>()
        );
        assert_eq!(plan.history[i], kept.history[i]);
        assert!(scores[i] <= singles[0].1[i]);
        assert_eq!(best, [2, 0][i], "which bend wins sample {i}");
    }
    // Ranked by the initial paths instead: each sample is planned under the bend whose
    // unoptimised path penetrates least, and only under that one.
    let probes: Vec<Config> = configs
        .iter()
        .map(|k| {
            let mut k = k.clone();
            k.planner.max_iters = 0;
            k
        })
        .collect();
    let initial: Vec<Vec<f64>> = probes
        .iter()
        .map(|k| {
            let p = planner(&c, k);
            let plan = p.plan(&field, &s, &t).unwrap();
            assert_eq!(plan.history[0].len(), 1, "a probe evaluates once");
            p.approach_penetration(&field, &plan.frames).unwrap()
        })
        .collect();
    println!(
        "approach C_ptr per bend {bends:?}: planned {:?}, initial {initial:?}",
        singles.iter().map(|s| &s.1).collect::<Vec<_>>()
    );
    let multi = MultiStart {
        planners: configs.iter().map(|k| planner(&c, k)).collect(),
        probes: probes.iter().map(|k| planner(&c, k)).collect(),
    };
    let plan = multi.plan_batch(&field, &s, &t).unwrap();
    for i in 0..2 {
        let best = (0..bends.len())
            .min_by(|&a, &b| initial[a][i].total_cmp(&initial[b][i]))
            .unwrap();
        let kept = &singles[best].0;
        let d = max_diff(&plan.frames.get(i as i64), &kept.frames.get(i as i64));
        assert!(
            d < 1e-4,
            "sample {i}: {d} m from the plan of bend {} (initial scores {:?})",
            bends[best],
            initial.iter().map(|s| s[i]).collect::<Vec<_>>()
        );
        assert_eq!(plan.history[i].len(), kept.history[i].len());
        assert_eq!(best, [2, 0][i], "which bend's initial path wins sample {i}");
    }
}

/// JTO alone as a grasp refiner: a palm-down pose sunk 1 cm into the ball comes out
/// with less than half its depth, one raised 1.5 cm above it with less than half the
/// gap; a NaN target fails alone and keeps its input.
#[test]
fn refine_residual_moves_each_finger_joint_by_the_grasp_cost_of_theta() {
    // `jto.refine_residual`: with HPoser JTO also refines the target's round-trip
    // residual, so that its fingers move in θp. Its gradient through the joint pass
    // (the hand's CPU pass, deferred) must be ∂C_grasp/∂θp of the same hand computed in
    // θ through libtorch's layer (θp = D(z) + residual; the stay term off); a plan with it
    // ends exactly at its refined target, whose fingers differ from the latent-only
    // refinement's and penetrate less than the input's.
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.omega = [100.0, 20.0, 0.0];
    let (layer, field) = in_f64(&c);
    let hp = prior(Kind::Double);
    let pl = in_latent(&c, &cfg, &layer, &hp);
    let theta_space = Planner {
        layer: &layer,
        ..planner(&c, &cfg)
    };
    let (s, t) = (row64(&c.start), row64(&sunk_target(&c, 0.01, 0.5)));
    let ends = pl.ends(&s, &t).unwrap().expect("exact ends with a prior");
    // As the planner takes them: codes without the encoder's graph.
    let (zs, zt) = (pl.encode(&s).detach(), pl.encode(&t).detach());
    let live = ends.target.copy().set_requires_grad(true);
    let original = Tensor::cat(&[&zt, &ends.target], 1);
    let a = Tensor::full([1, 11], -4.0, (Kind::Double, Device::Cpu));
    let mut pending = Vec::new();
    let (_, g) = pl
        .joint_costs(
            &field,
            &zs,
            &zt,
            &original,
            &a,
            &a,
            true,
            Some(&ends),
            GraspTerms {
                live: Some(&live),
                ..GraspTerms::default()
            },
            Some(&mut pending),
        )
        .unwrap();
    g.unwrap().sum(Kind::Double).backward();
    pl.finish_backward(pending).unwrap();
    let got = live.grad();
    let th = pl
        .hand_params(&zt.unsqueeze(1), Some(&ends.target.unsqueeze(1)))
        .squeeze_dim(1)
        .detach()
        .set_requires_grad(true);
    assert!(max_diff(&th, &t) < 1e-9, "exact ends: the target itself");
    let cost = theta_space
        .grasp_cost(&field, &th, &th.detach(), None)
        .unwrap();
    cost.sum(Kind::Double).backward();
    let want = th.grad().narrow(1, 6, 45);
    let scale = f64::try_from(want.abs().max()).unwrap();
    assert!(
        scale > 1e-3,
        "the fingers must feel the cost for the test to mean anything"
    );
    let d = max_diff(&got, &want);
    assert!(
        d < 1e-8 * scale,
        "∂C/∂residual differs from ∂C/∂θp by {d} (scale {scale})"
    );

    // Whole plans, the stay term back on.
    let mut on = Config::default();
    on.jto.refine_residual = true;
    let base = Config::default();
    let plan = |cfg: &Config| {
        in_latent(&c, cfg, &layer, &hp)
            .plan(&field, &s, &t)
            .unwrap()
    };
    let (with, without) = (plan(&on), plan(&base));
    let last = with.frames.select(1, with.frames.size()[1] - 1);
    assert!(
        max_diff(&last, &with.target) < 1e-9,
        "the plan ends at its target"
    );
    let fingers = |p: &tpgp_opt::Plan| p.target.narrow(1, 6, 45);
    assert!(max_diff(&fingers(&with), &fingers(&without)) > 1e-3);
    let depth = |p: &Tensor| {
        let (d, _, _) = theta_space
            .posed_distances(&field, &p.unsqueeze(1), None)
            .unwrap();
        f64::try_from((-d).relu().sum(Kind::Double)).unwrap()
    };
    let (before, after) = (depth(&t), depth(&with.target));
    assert!(
        after < 0.5 * before,
        "summed penetration {before} → {after}"
    );
}

#[test]
fn attraction_within_pulls_only_the_vertices_near_the_surface_at_the_input() {
    // `jto.attraction_within`: JTO's C_att counts only the attraction vertices within the
    // key's distance of the surface at the input target. The mask is checked against the
    // ball's exact distance at the vertices libtorch's layer poses (the grid errs by a
    // fraction of its 3 mm cell: vertices within 1 mm of the threshold are not compared),
    // and C_att of the joint pass against the masked sum of the grid's own values there.
    let c = case();
    let mut cfg = Config::default();
    cfg.jto.attraction_within = 0.01;
    cfg.jto.omega = [0.0, 1.0, 0.0];
    let (layer, field) = in_f64(&c);
    let pl = Planner {
        layer: &layer,
        ..planner(&c, &cfg)
    };
    let t = row64(&sunk_target(&c, 0.01, 0.5));
    let mask = pl
        .attraction_mask(&field, &t)
        .unwrap()
        .expect("the key is on");
    let mask: Vec<f64> = Vec::try_from(mask.view([-1])).unwrap();
    let ids: Vec<i64> = Vec::try_from(&pl.attraction).unwrap();
    assert_eq!(mask.len(), ids.len());
    let v = layer.forward_pose(&t).unwrap().vertices;
    let v: Vec<f64> = Vec::try_from(v.view([-1])).unwrap();
    let at = |i: i64| [0, 1, 2].map(|k| v[3 * i as usize + k]);
    let exact = sdf::ExactSdf::new(&c.ball, "ball").unwrap();
    let (mut near, mut compared) = (0, 0);
    for (&i, &m) in ids.iter().zip(&mask) {
        let d = exact.distance(at(i)).abs();
        near += usize::from(m == 1.0);
        if (d - 0.01).abs() > 0.001 {
            compared += 1;
            assert_eq!(m, f64::from(u8::from(d < 0.01)), "vertex {i} at {d} m");
        }
    }
    assert!(
        near > 0 && near < ids.len() && compared > ids.len() / 2,
        "{near} of {} near, {compared} compared",
        ids.len()
    );
    // C_att with the mask: the grid's |value| summed over the masked vertices.
    let a = Tensor::full([1, 51], -4.0, (Kind::Double, Device::Cpu));
    let grasp = |m: Option<&Tensor>| {
        let (_, g) = pl
            .joint_costs(
                &field,
                &row64(&c.start),
                &t,
                &t,
                &a,
                &a,
                true,
                None,
                GraspTerms {
                    att_mask: m,
                    ..GraspTerms::default()
                },
                None,
            )
            .unwrap();
        f64::try_from(g.unwrap().sum(Kind::Double)).unwrap()
    };
    let m = Tensor::from_slice(&mask).view([1, -1]);
    let want: f64 = ids
        .iter()
        .zip(&mask)
        .map(|(&i, &w)| w * c.grid.value_at(at(i)).abs())
        .sum();
    let got = grasp(Some(&m));
    assert!((got - want).abs() < 1e-9 * want.max(1.0), "{got} vs {want}");
    assert_eq!(grasp(Some(&m.ones_like())), grasp(None));
    // Off (0, the default) or without JTO there is no mask.
    cfg.jto.attraction_within = 0.0;
    assert!(
        planner(&c, &cfg)
            .attraction_mask(&field, &t)
            .unwrap()
            .is_none()
    );
}

#[test]
fn jto_alone_lifts_a_sunk_grasp_lowers_a_raised_one_and_fails_a_nan_one_alone() {
    use tpgp_opt::GraspRefiner;
    let c = test_fixtures::case();
    let cfg = Config::default();
    let pl = planner(&c, &cfg);
    let touching = c.touching();
    let (mut sunk, mut raised) = (touching, touching);
    sunk[2] -= 0.01;
    raised[2] += 0.015;
    let mut nan = touching;
    nan[10] = f64::NAN;
    let rows: Vec<f64> = [sunk, raised, nan].concat();
    let target = Tensor::from_slice(&rows).view([3, 51]).to_kind(Kind::Float);
    let field = GridSdf::new(&[&c.grid, &c.grid, &c.grid], Device::Cpu, Kind::Float).unwrap();
    let r = pl.refine(&field, &target).unwrap();
    // Mean depth of the hand's vertices inside the ball (C_ptr of the grasp), metres.
    let depth = |p: &[f64; 51]| -> f64 {
        let t = Tensor::from_slice(p).view([1, 1, 51]).to_kind(Kind::Float);
        let v = pl.hand(&t).unwrap().vertices.reshape([1, -1, 3]);
        let f1 = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
        let d = f1.lookup(&v).unwrap();
        f64::try_from((-d).clamp_min(0.0).mean(Kind::Double)).unwrap()
    };
    let row = |i: i64| -> [f64; 51] {
        let v: Vec<f64> = Vec::try_from(r.target.get(i).to_kind(Kind::Double)).unwrap();
        v.try_into().unwrap()
    };
    let (d0, d1) = (depth(&sunk), depth(&row(0)));
    assert!(d0 > 1e-4 && d1 < 0.5 * d0, "sunk: depth {d0} → {d1}");
    let (g0, g1) = (c.closest(&raised), c.closest(&row(1)));
    assert!(g0 > 0.01 && g1 < 0.5 * g0, "raised: gap {g0} → {g1}");
    assert!(
        matches!(r.status[2], tpgp_opt::Status::Failed(_)),
        "{:?}",
        r.status
    );
    assert!(!matches!(r.status[0], tpgp_opt::Status::Failed(_)));
    let kept: Vec<f64> = Vec::try_from(r.target.get(2).to_kind(Kind::Double)).unwrap();
    assert!(kept[10].is_nan() && (kept[2] - nan[2]).abs() < 1e-6);
}

/// The closing segment: exact ends, the minimum-jerk profile between them.
#[test]
fn the_closing_segment_runs_the_minimum_jerk_profile_to_the_grasp() {
    let from = Tensor::zeros([2, 51], (Kind::Double, Device::Cpu));
    let to = Tensor::ones([2, 51], (Kind::Double, Device::Cpu)) * 2.0;
    let seg = tpgp_opt::closing_segment(&from, &to, 4);
    assert_eq!(seg.size(), vec![2, 4, 51]);
    let s: Vec<f64> = Vec::try_from(seg.select(0, 1).select(1, 7)).unwrap();
    // s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ at τ = 1/4, 1/2, 3/4, 1, times the distance 2.
    let want = [0.103_515_625, 0.5, 0.896_484_375, 1.0].map(|x| 2.0 * x);
    for (a, b) in s.iter().zip(want) {
        assert!((a - b).abs() < 1e-12, "{s:?}");
    }
}

/// Plan to a pre-grasp raised 1.5 cm above the ball, then close: the first T + 1 frames
/// are the plan alone, `close_frames` more end on JTO's refinement of the pre-grasp,
/// which has closed most of the gap; the plan's target is that grasp.
#[test]
fn plan_then_close_appends_a_closing_onto_the_refined_pre_grasp() {
    use tpgp_opt::{GraspRefiner, PlanThenClose, TrajectoryPlanner};
    let c = test_fixtures::case();
    let mut cfg = Config::default();
    cfg.jto.enabled = false;
    cfg.planner.max_iters = 20;
    let mut jto_cfg = Config::default();
    jto_cfg.jto.iters = 40;
    let mut raised = c.touching();
    raised[2] += 0.015;
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let (s, t) = (row(&c.start), row(&raised));
    let alone = planner(&c, &cfg).plan_batch(&field, &s, &t).unwrap();
    let k = 5;
    let both = PlanThenClose {
        planner: Box::new(planner(&c, &cfg)),
        closer: Box::new(planner(&c, &jto_cfg)),
        frames: k,
    }
    .plan_batch(&field, &s, &t)
    .unwrap();
    let n = cfg.planner.frames as i64 + 1;
    assert_eq!(both.frames.size(), vec![1, n + k as i64, 51]);
    assert_eq!(
        max_diff(&both.frames.narrow(1, 0, n), &alone.frames),
        0.0,
        "the plan's own frames changed"
    );
    let pre = alone.frames.select(1, n - 1);
    let grasp = planner(&c, &jto_cfg).refine(&field, &pre).unwrap().target;
    let last = both.frames.select(1, n + k as i64 - 1);
    assert!(max_diff(&last, &grasp) < 1e-6 && max_diff(&both.target, &grasp) < 1e-6);
    let pose = |x: &Tensor| -> [f64; 51] {
        let v: Vec<f64> = Vec::try_from(x.get(0).to_kind(Kind::Double)).unwrap();
        v.try_into().unwrap()
    };
    let (g0, g1) = (c.closest(&pose(&pre)), c.closest(&pose(&last)));
    assert!(g0 > 0.01 && g1 < 0.5 * g0, "gap {g0} → {g1}");
}

/// The open hand's posed vertices and skeleton points (`planner.skeleton`'s) for `pose`.
fn skeleton_of(layer: &HandLayer, pose: &[f64; 51]) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let out = layer
        .forward_pose(&Tensor::from_slice(pose).view([1, 51]))
        .unwrap();
    let pts = |x: &Tensor| -> Vec<[f64; 3]> {
        Vec::<f64>::try_from(x.to_kind(Kind::Double).flatten(0, -1))
            .unwrap()
            .chunks(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect()
    };
    let skeleton = layer.skeleton(&out.joints, &out.vertices);
    (pts(&out.vertices), pts(&skeleton))
}

#[test]
fn the_skeleton_lies_inside_the_hand_and_counts_a_wall_its_vertices_straddle() {
    let h = open_hand();
    let layer = HandLayer::new(h, Device::Cpu, Kind::Double, true).unwrap();
    // Inside the closed hand (winding number, independent of the skeleton's weights)
    // at rest and in eight poses with every joint flexed by up to 46°.
    let mut rng = util::SplitMix(7);
    let mut outside = 0;
    for k in 0..9 {
        let flex: [f64; 15] = std::array::from_fn(|_| rng.uniform() * 0.8 * f64::from(k.min(1)));
        let mut pose = [0.0; 51];
        pose[6..].copy_from_slice(&h.anatomical_pose(&flex, &[0.0; 15]));
        let (verts, skel) = skeleton_of(&layer, &pose);
        assert_eq!(skel.len(), 76);
        let hand = metrics::closed_hand(h, &verts);
        for (i, p) in skel.iter().enumerate() {
            let w = sdf::winding::winding_number(&hand, *p);
            if w > 0.5 {
                continue;
            }
            // Skinning loses volume at a flexed joint (the thumb's base at 45° leaves
            // one point 1 mm outside): allowed within 1.5 mm, never at rest.
            let d = sdf::ExactSdf::new(&hand, "hand").unwrap().distance(*p);
            assert!(
                k > 0 && d < 1.5e-3,
                "pose {k}: skeleton point {i} outside the hand (winding {w}, {d} m out)"
            );
            outside += 1;
        }
    }
    assert!(
        outside <= 2,
        "{outside} of 684 skeleton points outside the hand"
    );
    // A 6 mm wall across the index finger's middle phalanx (the rest hand's fingers run
    // along +x): the term is planner.skeleton × Σ max(margin − d, 0) over the points,
    // d the wall's exact distance, however few vertices lie inside it.
    let (verts, skel) = skeleton_of(&layer, &[0.0; 51]);
    let j = h.rest_joints();
    let x0 = 0.5 * (j[2][0] + j[3][0]);
    let (y0, z0) = (j[2][1], j[2][2]);
    let (lo, hi) = (
        [x0 - 0.003, y0 - 0.04, z0 - 0.04],
        [x0 + 0.003, y0 + 0.04, z0 + 0.04],
    );
    let wall = mesh::primitives::cuboid(lo, hi);
    let exact = sdf::ExactSdf::new(&wall, "wall").unwrap();
    let grid = GridData::sample(&exact, 0.001, 0.02, None).unwrap();
    let field = GridSdf::new(&[&grid], Device::Cpu, Kind::Double).unwrap();
    let margin = 0.003;
    let distance = |p: &[f64; 3]| {
        // Inside the slab: minus the depth; outside: the distance to the box.
        let out: Vec<f64> = (0..3).map(|k| (lo[k] - p[k]).max(p[k] - hi[k])).collect();
        let outside = out.iter().map(|d| d.max(0.0).powi(2)).sum::<f64>().sqrt();
        if outside > 0.0 {
            outside
        } else {
            out.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        }
    };
    let truth: f64 = skel.iter().map(|p| (margin - distance(p)).max(0.0)).sum();
    let vertex_depth: f64 = verts.iter().map(|p| (-distance(p)).max(0.0)).sum();
    assert!(
        truth > 0.01,
        "the wall should reach the index finger's bone ({truth})"
    );
    let ptr = |weight: f64| {
        let mut cfg = Config::default();
        cfg.planner.clearance = 0.0;
        cfg.planner.skeleton = weight;
        cfg.planner.skeleton_margin = margin;
        let c = case();
        let mut pl = planner(&c, &cfg);
        pl.layer = &layer;
        let (ptr, _) = pl
            .frame_costs(
                &field,
                &Tensor::zeros([1, 1, 51], (Kind::Double, Device::Cpu)),
            )
            .unwrap();
        f64::try_from(ptr.sum(Kind::Double)).unwrap()
    };
    let (without, with) = (ptr(0.0), ptr(10.0));
    assert!(
        (without - vertex_depth).abs() < 2e-4 * vertex_depth.max(1e-3),
        "vertex C_ptr {without} against the wall's exact depth {vertex_depth}"
    );
    assert!(
        ((with - without) - 10.0 * truth).abs() < 1e-3 * truth * 10.0,
        "skeleton term {} against {}",
        with - without,
        10.0 * truth
    );
    assert!(
        10.0 * truth > 3.0 * vertex_depth,
        "the wall should count far more through the bones ({truth}) than the vertices ({vertex_depth})"
    );
}

#[test]
fn backing_off_opens_each_pressing_finger_to_the_surface_along_a_ramp() {
    let c = case();
    let h = open_hand();
    // A target 2.5 cm down into the ball with the fingers half closed, and JTO's
    // attraction far above its penetration weight: it leaves fingers pressed in.
    let target = sunk_target(&c, 0.025, 0.5);
    let plan_with = |back_off: f64| {
        let mut cfg = Config::default();
        cfg.planner.max_iters = 40;
        cfg.planner.back_off = back_off;
        cfg.jto.omega = [2.0, 20.0, 0.2];
        let mut pl = planner(&c, &cfg);
        pl.preshape = tpgp_opt::Preshape::new(h, &cfg.planner);
        let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
        pl.plan(&field, &row(&c.start), &row(&target)).unwrap()
    };
    let (plain, backed) = (plan_with(0.0), plan_with(0.001));
    // Each finger's deepest vertex in the exact SDF of the ball, metres.
    let exact = sdf::ExactSdf::new(&c.ball, "ball").unwrap();
    let layer = HandLayer::new(h, Device::Cpu, Kind::Double, true).unwrap();
    let deepest = |pose: &Tensor| -> Vec<f64> {
        let v = layer
            .forward_pose(&pose.to_kind(Kind::Double).view([1, 51]))
            .unwrap()
            .vertices;
        let v: Vec<f64> = Vec::try_from(v.flatten(0, -1)).unwrap();
        mano::Finger::ALL
            .iter()
            .map(|f| {
                h.finger_vertices(&[*f])
                    .iter()
                    .map(|&i| {
                        let k = 3 * i as usize;
                        -exact.distance([v[k], v[k + 1], v[k + 2]])
                    })
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect()
    };
    let (before, after) = (deepest(&plain.target), deepest(&backed.target));
    println!("deepest vertex per finger (m): {before:?} → {after:?}");
    assert!(
        before.iter().filter(|&&d| d > 0.002).count() >= 2,
        "the refined target should press at least two fingers in: {before:?}"
    );
    let theta = |p: &Tensor| -> Vec<f64> {
        Vec::try_from(p.to_kind(Kind::Double).flatten(0, -1)).unwrap()[6..].to_vec()
    };
    let fully_open = |f: usize| {
        // The finger opened the whole pre-shaping angle, computed here from the rest
        // frames.
        let joints = mano::Finger::ALL[f].joints();
        let axes: [[f64; 3]; 15] = std::array::from_fn(|j| {
            if joints.contains(&(j + 1)) {
                h.rest_frames()[j].flexion_axis
            } else {
                [0.0; 3]
            }
        });
        let open = mano::open_fingers(&theta(&plain.target), &axes, 20f64.to_radians());
        let got = theta(&backed.target);
        joints
            .iter()
            .flat_map(|&j| 3 * (j - 1)..3 * j)
            .all(|k| (open[k] - got[k]).abs() < 1e-5)
    };
    for (f, (b, a)) in before.iter().zip(&after).enumerate() {
        if *b > 0.001 {
            // Within the bisection's resolution and the grid's interpolation error, or
            // as far as the whole opening takes it.
            assert!(
                *a < 0.0015 || (fully_open(f) && a < b),
                "finger {f}: {b} → {a}"
            );
        } else {
            assert!(
                (a - b).abs() < 1e-6,
                "finger {f} did not press in and moved: {b} → {a}"
            );
        }
    }
    // The wrist untouched; θp changed by the ramp i / T of the target's change, so the
    // start stays and no third difference is added.
    let t = plain.frames.size()[1] - 1;
    let change = &backed.target - &plain.target;
    let diff = &backed.frames - &plain.frames;
    assert!(
        max_diff(
            &change.narrow(1, 0, 6),
            &change.narrow(1, 0, 6).zeros_like()
        ) == 0.0
    );
    for i in 0..=t {
        let want = &change * (i as f64 / t as f64);
        assert!(
            max_diff(&diff.select(1, i), &want) < 1e-6,
            "frame {i} moved by other than the ramp"
        );
    }
}

#[test]
fn an_early_wrist_arrival_runs_the_wrist_on_its_own_clock_and_leaves_the_fingers() {
    let c = case();
    // F(x) = x: each value is at its clock's time.
    let (mut cfg, x, a) = straight_paths();
    let target = sunk_target(&c, 0.0, 0.5);
    let (s, t) = (row64(&c.start), row64(&target));
    let n = cfg.planner.frames;
    let plain = planner(&c, &cfg).path(&s, &t, &a, &a, &x).get(0);
    cfg.planner.wrist_arrival = 0.8;
    let early = planner(&c, &cfg).path(&s, &t, &a, &a, &x).get(0);
    for i in 0..=n {
        let xi = i as f64 / n as f64;
        let w = (xi / 0.8).min(1.0);
        let want_wrist = &s.get(0).narrow(0, 0, 6) * (1.0 - w) + &t.get(0).narrow(0, 0, 6) * w;
        let got = early.get(i as i64);
        assert!(
            max_diff(&got.narrow(0, 0, 6), &want_wrist) < 1e-9,
            "frame {i}: the wrist is not at min(x / 0.8, 1)"
        );
        assert_eq!(
            max_diff(&got.narrow(0, 6, 45), &plain.get(i as i64).narrow(0, 6, 45)),
            0.0,
            "frame {i}: the fingers moved"
        );
    }
}
