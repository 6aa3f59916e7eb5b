//! TOCH: the correspondence field of a box-shaped hand computed by hand, the fitting
//! recovering a known motion from its exact field, exact resume and reload, and a
//! trained network's field closer to the truth than its input's.

#[path = "../../refiners/tests/common/mod.rs"]
#[allow(dead_code)]
mod common;
mod reaches;

use motion_nets::toch::field::{Corr, HandGeometry, frame_field};
use motion_nets::toch::{Toch, TochPlanner, correspondence, pins};
use reaches::{reach, reach_data, rows};
use tch::{Kind, Tensor};
use test_fixtures::Ball;
use tpgp_config::{DataConfig, TochConfig};
use tpgp_opt::TrajectoryPlanner;

fn small() -> TochConfig {
    TochConfig {
        window: 31,
        points: 64,
        decoder_points: 64,
        pool: 256,
        width: 4,
        latent: 8,
        batch_size: 4,
        perturbations: 2,
        epochs: 2,
        coarse_iters: 20,
        fine_iters: 40,
        ..TochConfig::default()
    }
}

/// A 2 cm cube [0.02, 0.04]³ as a hand, faces wound outward, its canonical points the
/// vertices doubled (so a hit's canonical point is twice where it hit).
fn cube() -> (HandGeometry, Vec<[f64; 3]>) {
    let v: Vec<[f64; 3]> = (0..8)
        .map(|i| [0, 1, 2].map(|k| if i >> k & 1 == 1 { 0.04 } else { 0.02 }))
        .collect();
    // Each face's four corners, counter-clockwise seen from outside.
    let quads = [
        [0, 2, 3, 1], // z = 0.02 (bottom, seen from below)
        [4, 5, 7, 6], // z = 0.04
        [0, 1, 5, 4], // y = 0.02
        [2, 6, 7, 3], // y = 0.04
        [0, 4, 6, 2], // x = 0.02
        [1, 3, 7, 5], // x = 0.04
    ];
    let faces = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    (
        HandGeometry {
            faces,
            canonical: v.iter().map(|p| p.map(|x| 2.0 * x)).collect(),
            outward: 1.0,
        },
        v,
    )
}

/// Rays by hand: from below along +z the bottom face at 2 cm; from the cube's centre
/// (inside the "hand") along +z the ray leaves through the top, so TOCH's flipped normal
/// meets the bottom 1 cm away, negative; a normal pointing away, a point beyond the
/// threshold and a ray past the cube have none.
#[test]
fn the_field_of_a_box_hand_is_what_the_rays_give() {
    let (geom, v) = cube();
    let (up, down, side) = ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]);
    let points = [
        [0.025, 0.035, 0.0],
        [0.03, 0.03, 0.03],
        [0.03, 0.03, 0.0],
        [0.03, 0.03, -0.2],
        [0.1, 0.03, 0.0],
        [0.0, 0.03, 0.03],
    ];
    let normals = [up, up, down, up, up, side];
    let f = frame_field(&geom, &v, &points, &normals, 0.1);
    let close = |c: Option<Corr>, dist: f64, hand: [f64; 3], dir: [f64; 3]| {
        let c = c.unwrap_or_else(|| panic!("no correspondence where {dist} was due"));
        assert!(
            (c.dist - dist).abs() < 1e-12,
            "distance {} for {dist}",
            c.dist
        );
        for k in 0..3 {
            assert!(
                (c.hand[k] - hand[k]).abs() < 1e-12,
                "{:?} for {hand:?}",
                c.hand
            );
        }
        assert_eq!(c.dir, dir);
    };
    close(f[0], 0.02, [0.05, 0.07, 0.04], up);
    close(f[1], -0.01, [0.06, 0.06, 0.04], down);
    assert_eq!(f[2], None, "a normal pointing away from the hand");
    assert_eq!(f[3], None, "20 cm is past the 10 cm threshold");
    assert_eq!(f[4], None, "a ray that passes the cube");
    close(f[5], 0.02, [0.04, 0.06, 0.06], side);
    // The grid's ray cast agrees with testing every triangle: random rays through the
    // cube's neighbourhood hit it at the distance a brute-force cast gives.
    let mut rng = util::SplitMix(7);
    let mut hits = 0;
    for _ in 0..2000 {
        let p = [0, 1, 2].map(|_| 0.06 * rng.uniform() - 0.0);
        let d = [0, 1, 2].map(|_| rng.gaussian());
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let d = d.map(|x| x / len);
        let got = frame_field(&geom, &v, &[p], &[d], 0.1)[0];
        let brute = brute_first_hit(&v, &geom.faces, p, d);
        let inside = p.iter().all(|x| (0.02..0.04).contains(x));
        match (got, brute) {
            (Some(c), Some(t)) if !inside => {
                hits += 1;
                assert!((c.dist - t).abs() < 1e-9, "grid {} vs brute {t}", c.dist);
            }
            (None, None) if !inside => {}
            (Some(c), _) if inside => {
                let back = brute_first_hit(&v, &geom.faces, p, d.map(|x| -x)).unwrap();
                assert!((c.dist + back).abs() < 1e-9, "{} vs −{back}", c.dist);
            }
            (g, b) => panic!("at {p:?} along {d:?}: grid {g:?}, brute {b:?}"),
        }
    }
    assert!(hits > 100, "only {hits} rays hit");
    // An exploded hand (a diverged pose) gets a bounded grid, not a panic or an
    // unbounded allocation; a non-finite one corresponds to nothing.
    let huge: Vec<[f64; 3]> = v.iter().map(|p| p.map(|x| x * 1e6)).collect();
    assert_eq!(frame_field(&geom, &huge, &points, &normals, 0.1).len(), 6);
    let nan = vec![[f64::NAN; 3]; v.len()];
    assert!(
        frame_field(&geom, &nan, &points, &normals, 0.1)
            .iter()
            .all(Option::is_none)
    );
}

/// The first t > 0 where p + t d meets a triangle (every triangle tested).
fn brute_first_hit(v: &[[f64; 3]], faces: &[[usize; 3]], p: [f64; 3], d: [f64; 3]) -> Option<f64> {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    faces
        .iter()
        .filter_map(|f| {
            // The plane's hit, then inside the triangle by the edge normals' signs.
            let (a, b, c) = (v[f[0]], v[f[1]], v[f[2]]);
            let n = cross(sub(b, a), sub(c, a));
            let den = dot(n, d);
            if den.abs() < 1e-14 {
                return None;
            }
            let t = dot(n, sub(a, p)) / den;
            let q = [p[0] + t * d[0], p[1] + t * d[1], p[2] + t * d[2]];
            let s = [(a, b), (b, c), (c, a)].map(|(x, y)| dot(cross(sub(y, x), sub(q, x)), n));
            (t > 1e-9 && t <= 0.1 && s.iter().all(|&x| x >= 0.0)).then_some(t)
        })
        .min_by(f64::total_cmp)
}

/// The fitting recovers a known motion from its exact field: the reach's own field on
/// the ball pins the straight line (the same start and grasp, other timing) back onto
/// the reach — the frames with pins end within a fifth of their distance from it.
#[test]
fn the_fitting_recovers_a_known_motion_from_its_exact_field() {
    // Creating the network draws its initial weights from libtorch's global generator,
    // which a training in another test seeds and draws from.
    let _one = common::one_training();
    let b = Ball::default();
    let layer = b.layer();
    let geom = HandGeometry::new(layer, 1.0).unwrap();
    let field = b.case.field(1);
    let grasp = b.turned(0.7);
    let truth = reach(&grasp);
    let frames = truth.len() - 1;
    let pts = refiners::grasptta::object_points(&field, 256, Kind::Double).unwrap();
    let nm = refiners::contactopt::surface_normals(&field, &pts).unwrap();
    let v = layer
        .forward_pose(&rows(&truth))
        .unwrap()
        .vertices
        .unsqueeze(0);
    let (mask, hand, dist) = correspondence(&geom, &v, &pts, &nm, &field, 0.1).unwrap();
    let marked = mask.gt(0.5);
    let per_frame: Vec<f64> = Vec::try_from(
        mask.sum_dim_intlist(&[2i64][..], false, Kind::Double)
            .view([-1]),
    )
    .unwrap();
    assert!(
        per_frame[frames] > 10.0 && per_frame[0] == 0.0,
        "correspondences per frame: {per_frame:?}"
    );
    let p = pins(&geom, &marked, &hand, &dist, (&pts, &nm)).unwrap();
    let cfg = TochConfig {
        coarse_iters: 50,
        fine_iters: 150,
        ..TochConfig::default()
    };
    let net = Toch::new(&small(), layer.num_vertices(), tch::Device::Cpu);
    let planner = TochPlanner {
        net: &net,
        layer,
        geom,
        frames,
        cfg: &cfg,
    };
    let start = rows(&truth[..1]);
    let line = tpgp_opt::mapping::linear(&start, &rows(&[grasp]), frames);
    let fit = planner.fit(&line, &p).unwrap();
    let fitted = fit.frames;
    assert_eq!(fit.finite, [true]);
    let h = &fit.history[0];
    assert_eq!(h.len(), 200);
    assert!(
        h[199] < 0.1 * h[0],
        "the fitting cost {} → {}",
        h[0],
        h[199]
    );
    let verts = |m: &Tensor| layer.forward_pose(&m.reshape([-1, 51])).unwrap().vertices;
    let err = |m: &Tensor| -> Vec<f64> {
        Vec::try_from(
            (verts(m) - verts(&rows(&truth)))
                .norm_scalaropt_dim(2, [-1], false)
                .mean_dim(&[1i64][..], false, Kind::Double),
        )
        .unwrap()
    };
    let (before, after) = (err(&line), err(&fitted));
    let pinned: Vec<usize> = (1..=frames).filter(|&f| per_frame[f] >= 5.0).collect();
    assert!(pinned.len() >= 5, "frames with pins: {pinned:?}");
    let mean = |e: &[f64]| pinned.iter().map(|&f| e[f]).sum::<f64>() / pinned.len() as f64;
    assert!(
        mean(&before) > 0.005 && mean(&after) < 0.2 * mean(&before),
        "mean vertex error over the pinned frames {} → {} m",
        mean(&before),
        mean(&after)
    );
    assert_eq!(
        fitted.select(1, 0).to_kind(Kind::Double),
        start.to_kind(Kind::Double),
        "the start is held"
    );
}

#[test]
fn training_resumes_exactly_and_reloads_with_the_same_plans() {
    let _one = common::one_training();
    let b = Ball::default();
    let field = b.case.field(1);
    let noise = DataConfig::default();
    let data = reach_data(&b, &field, &noise, 4, &[0.4]);
    let dir = tempfile::tempdir().unwrap();
    let cfg = TochConfig {
        epochs: 3,
        ..small()
    };
    let use_only = TochConfig {
        fine_iters: 5,
        ..cfg.clone()
    };
    let network = TochConfig {
        width: 6,
        ..cfg.clone()
    };
    let (net, side) =
        common::assert_resumes_exactly::<Toch>(&b, &data, dir.path(), [&cfg, &use_only, &network]);
    assert_eq!(side.format, "tpgp-toch");
    let (loaded, _) =
        refiners::train::load_learner::<Toch>(&dir.path().join("a"), b.layer(), "open-hand")
            .unwrap();
    let starts: Vec<[f64; 51]> = data.val.approach.iter().map(|a| a[0]).collect();
    let field1 = b.case.field(starts.len());
    let plan = |n: &Toch| {
        TochPlanner {
            net: n,
            layer: b.layer(),
            geom: HandGeometry::new(b.layer(), n.config.canonical_scale).unwrap(),
            frames: 30,
            cfg: &cfg,
        }
        .plan_batch(&field1, &rows(&starts), &rows(&data.val.gt))
        .unwrap()
    };
    let (p1, p2) = (plan(&net), plan(&loaded));
    assert!(
        p1.frames.equal(&p2.frames),
        "the reloaded network plans alike"
    );
    assert_eq!(p1.frames.size(), [1, 31, 51]);
    assert!(p1.target.equal(&p1.frames.select(1, 30)));
}

/// Trained on four reaches (200 steps), TOCH's loss on them halves and the denoised
/// field of held-out reaches' straight lines comes closer to their true fields than the
/// lines' own at its best epoch (on so little data its mask later swings between
/// marking too little and too much: the curve is in the message).
#[test]
fn a_trained_network_denoises_the_straight_lines_field() {
    let _one = common::one_training();
    let b = Ball::default();
    let field = b.case.field(1);
    let noise = DataConfig::default();
    let data = reach_data(&b, &field, &noise, 4, &[0.4, 2.0]);
    let dir = tempfile::tempdir().unwrap();
    let cfg = TochConfig {
        epochs: 25,
        perturbations: 4,
        lr: 1e-3,
        width: 8,
        latent: 16,
        ..small()
    };
    let (_, side) = refiners::train::fit::<Toch>(
        &common::spec(&cfg, 3, &data, dir.path().to_owned(), None),
        b.layer(),
        |_, _, _, _| {},
    )
    .unwrap();
    let (first, last) = (side.stats[0].train_loss, side.stats[24].train_loss);
    let best = side
        .stats
        .iter()
        .map(|s| s.val_error)
        .fold(f64::INFINITY, f64::min);
    let curve: Vec<(f64, f64)> = side
        .stats
        .iter()
        .map(|s| (s.train_loss, s.val_error))
        .collect();
    assert!(
        last < 0.6 * first && best < 0.95 * side.val_input_error,
        "training loss {first} → {last}; validation error at best {best} mm (the line's {}); {curve:?}",
        side.val_input_error
    );
}
