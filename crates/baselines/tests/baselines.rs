//! Each baseline reduces its own objective and respects the endpoints; CHOMP's update is
//! covariant (A⁻¹ checked against a dense solve) and smoother than plain gradient
//! descent on the same cost; CEM is reproducible and independent of its batch.

use baselines::chomp::{smoothness_inverse, smoothness_matrix};
use baselines::{Cem, Chomp, Linear};
use mano::open_hand;
use sdf::GridSdf;
use tch::{Device, Kind, Tensor};
use test_fixtures::case;
use tpgp_config::Config;
use tpgp_opt::{Planner, TrajectoryPlanner};

fn row(v: &[f64]) -> Tensor {
    Tensor::from_slice(v).view([1, 51]).to_kind(Kind::Float)
}

fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
    f64::try_from((a - b).abs().max()).unwrap()
}

/// Gaussian elimination with partial pivoting: an independent dense solve.
fn solve(a: &[f64], b: &[f64], n: usize) -> Vec<f64> {
    let mut m: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let mut r = a[i * n..(i + 1) * n].to_vec();
            r.push(b[i]);
            r
        })
        .collect();
    for c in 0..n {
        let p = (c..n)
            .max_by(|&x, &y| m[x][c].abs().total_cmp(&m[y][c].abs()))
            .unwrap();
        m.swap(c, p);
        for r in c + 1..n {
            let f = m[r][c] / m[c][c];
            for k in c..=n {
                m[r][k] -= f * m[c][k];
            }
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| m[r][k] * x[k]).sum();
        x[r] = (m[r][n] - s) / m[r][r];
    }
    x
}

#[test]
fn chomp_metric_inverse_matches_a_dense_solve() {
    let n = 39;
    let a = smoothness_matrix(n);
    // Pentadiagonal 6, −4, 1 inside (KᵀK of the 1, −2, 1 stencil), symmetric.
    assert_eq!(
        (a[5 * n + 5], a[5 * n + 6], a[5 * n + 7], a[5 * n + 8]),
        (6.0, -4.0, 1.0, 0.0)
    );
    assert_eq!(a[0], 5.0);
    let inv = smoothness_inverse(n).unwrap();
    let b: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
    let x = solve(&a, &b, n);
    let y: Vec<f64> = (0..n)
        .map(|i| (0..n).map(|k| inv[i * n + k] * b[k]).sum())
        .collect();
    let err = x
        .iter()
        .zip(&y)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max);
    let scale = x.iter().map(|v| v.abs()).fold(0.0, f64::max);
    assert!(
        err <= 1e-9 * scale,
        "A⁻¹b differs from the dense solve by {err}"
    );
}

/// Σ ‖second differences‖² of a trajectory `[1, T + 1, 51]` (translations in cm).
fn roughness(f: &Tensor) -> f64 {
    let scale = Tensor::cat(
        &[
            Tensor::full([3], 100.0, (Kind::Float, Device::Cpu)),
            Tensor::ones([48], (Kind::Float, Device::Cpu)),
        ],
        0,
    );
    f64::try_from(second(&(f * scale)).square().sum(Kind::Double)).unwrap()
}

#[test]
fn chomp_lowers_its_cost_keeps_the_endpoints_and_is_smoother_than_plain_descent() {
    let c = case();
    let mut cfg = Config::default();
    cfg.chomp.iterations = 60;
    let tpgp = || Planner {
        layer: &c.layer,
        config: &cfg.planner,
        jto: &cfg.jto,
        attraction: tpgp_opt::attraction_vertices(open_hand(), cfg.jto.attraction),
        prior: None,
        preshape: None,
    };
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let (s, t) = (row(&c.start), row(&c.target));
    let run = |covariant: bool, jto: bool| {
        Chomp {
            tpgp: tpgp(),
            cfg: &cfg.chomp,
            jto,
            covariant,
        }
        .plan_batch(&field, &s, &t)
        .unwrap()
    };
    let cov = run(true, false);
    let h = &cov.history[0];
    assert!(
        h.last().unwrap() < &(0.5 * h[0]),
        "cost {} → {}",
        h[0],
        h.last().unwrap()
    );
    let last = cfg.planner.frames as i64;
    assert_eq!(max_diff(&cov.frames.get(0).get(0), &s.get(0)), 0.0);
    assert_eq!(max_diff(&cov.frames.get(0).get(last), &t.get(0)), 0.0);
    let plain = run(false, false);
    let (rc, rp) = (roughness(&cov.frames), roughness(&plain.frames));
    println!("roughness: covariant {rc:.4}, plain {rp:.4}");
    assert!(rc < rp, "covariant {rc} not smoother than plain {rp}");
    // With JTO the end moves to the refined target, and only then; the path moves with
    // it (no jump in the last segment): the last frames' second difference is a small
    // part of the path's.
    let j = run(true, true);
    assert!(max_diff(&j.frames.get(0).get(last), &j.target.get(0)) == 0.0);
    assert!(max_diff(&j.target, &t) > 1e-4);
    let rj = roughness(&j.frames);
    let end = roughness(&j.frames.narrow(1, last - 2, 3));
    let before = roughness(&j.frames.narrow(1, 0, last - 1));
    println!(
        "with JTO: roughness {rj:.4}, of the last three frames {end:.6}, of the rest {before:.4}"
    );
    // Measured: 0.0003 against 0.14 (without the carry: 7.1 against 0.04, the jump).
    assert!(
        end < 0.1 * before,
        "the last frames' {end} against {before}"
    );
    assert!(rj < 10.0 * rc, "with JTO {rj} against {rc} without");
}

/// Second differences `[1, T − 1, D]` of a path `[1, T + 1, D]`.
fn second(f: &Tensor) -> Tensor {
    let t = f.size()[1];
    f.narrow(1, 0, t - 2) - f.narrow(1, 1, t - 2) * 2.0 + f.narrow(1, 2, t - 2)
}

#[test]
fn carrying_the_interior_with_the_end_keeps_every_second_difference() {
    let (t, d) = (40i64, 51i64);
    let opts = (Kind::Double, Device::Cpu);
    tch::manual_seed(3);
    let start = Tensor::randn([1, 1, d], opts);
    let interior = Tensor::randn([1, t - 1, d], opts);
    let end = Tensor::randn([1, 1, d], opts);
    let delta = Tensor::randn([1, d], opts) * 0.1;
    let moved = baselines::chomp::carry(&interior, &delta, t);
    let path = Tensor::cat(&[&start, &interior, &end], 1);
    let path2 = Tensor::cat(&[&start, &moved, &(&end + delta.unsqueeze(1))], 1);
    assert!(max_diff(&second(&path), &second(&path2)) < 1e-12);
    // Frame i moved by i / T of the end's move: the first by 1/40, the last interior one by 39/40.
    let first = &moved.get(0).get(0) - interior.get(0).get(0);
    assert!(max_diff(&first, &(delta.get(0) / 40.0)) < 1e-15);
    let near = &moved.get(0).get(t - 2) - interior.get(0).get(t - 2);
    assert!(max_diff(&near, &(delta.get(0) * (39.0 / 40.0))) < 1e-15);
}

#[test]
fn cem_lowers_its_cost_is_reproducible_and_batch_independent() {
    let c = case();
    let mut cfg = Config::default();
    cfg.cem.iterations = 6;
    cfg.cem.population = 16;
    let tpgp = || Planner {
        layer: &c.layer,
        config: &cfg.planner,
        jto: &cfg.jto,
        attraction: tpgp_opt::attraction_vertices(open_hand(), cfg.jto.attraction),
        prior: None,
        preshape: None,
    };
    let cem = Cem {
        tpgp: tpgp(),
        cfg: &cfg.cem,
        seed: 3,
    };
    let (s, t) = (row(&c.start), row(&c.target));
    let one = cem
        .plan_batch(
            &GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap(),
            &s,
            &t,
        )
        .unwrap();
    // Its best cost is below the cost of its starting mean (the planner's initial a, l).
    let init = Tensor::from_slice(&cfg.planner.initial_logits(51))
        .to_kind(Kind::Float)
        .view([2, 51]);
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let c0 = f64::try_from(
        tpgp()
            .trajectory_cost(&field, &s, &t, &init.narrow(0, 0, 1), &init.narrow(0, 1, 1))
            .unwrap()
            .sum(Kind::Double),
    )
    .unwrap();
    let best = *one.history[0].last().unwrap();
    assert!(
        best < c0,
        "CEM best {best} not below the initial mean's {c0}"
    );
    assert!(one.history[0].windows(2).all(|w| w[1] <= w[0]));
    let last = cfg.planner.frames as i64;
    assert!(max_diff(&one.frames.get(0).get(last), &t.get(0)) < 1e-6);
    assert!(max_diff(&one.frames.get(0).get(0), &s.get(0)) < 1e-6);
    // Same again, and the same inside a batch with another problem.
    let other = &s + 0.01;
    let two = cem
        .plan_batch(
            &GridSdf::new(&[&c.grid, &c.grid], Device::Cpu, Kind::Float).unwrap(),
            &Tensor::cat(&[&other, &s], 0),
            &Tensor::cat(&[&t, &t], 0),
        )
        .unwrap();
    assert!(max_diff(&two.frames.get(1), &one.frames.get(0)) < 1e-5);
    assert_eq!(two.history[1], one.history[0]);
}

#[test]
fn linear_is_evenly_spaced_between_the_endpoints() {
    let c = case();
    let field = GridSdf::new(&[&c.grid], Device::Cpu, Kind::Float).unwrap();
    let (s, t) = (row(&c.start), row(&c.target));
    let p = Linear { frames: 40 }.plan_batch(&field, &s, &t).unwrap();
    let f = p.frames.get(0);
    assert!(max_diff(&f.get(20), &((&s + &t) * 0.5).get(0)) < 1e-6);
    assert!(max_diff(&(f.get(1) - f.get(0)), &(f.get(40) - f.get(39))) < 1e-6);
    let bad = Linear { frames: 40 }.plan_batch(&field, &s.narrow(1, 0, 50), &t);
    assert!(bad.is_err());
}
