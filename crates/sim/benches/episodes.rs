//! Time of one lift (GSR) episode, one SD run and the hulls' support search,
//! single-threaded: `cargo bench -p sim`.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use rapier3d::parry::utils::point_cloud_support_point_id;
use rapier3d::prelude::Vector;
use tpgp_config::SimConfig;

fn bench(c: &mut Criterion) {
    let s = common::setup();
    let cfg = SimConfig::default();
    let palm = common::palm_target(&s);
    let hp = common::grasp(&s, palm);
    let (v, _) = common::forward(&s, palm, &hp);
    let links = sim::hand_link_hulls(mano::open_hand(), &v);
    let obj = common::cylinder();
    let mut g = c.benchmark_group("sim");
    g.sample_size(10);
    g.bench_function(
        "lift episode, PD hand (power grasp, 31 frames, 3.5 s simulated)",
        |b| b.iter(|| common::episode(&s, palm, &hp, &cfg)),
    );
    // The kinematic hand with the squeeze its own test uses.
    let kinematic = SimConfig {
        hand: tpgp_config::HandDrive::Kinematic,
        squeeze_deg: 5.0,
        ..cfg.clone()
    };
    g.bench_function("lift episode, kinematic hand (the same grasp)", |b| {
        b.iter(|| common::episode(&s, palm, &hp, &kinematic))
    });
    g.bench_function("SD run (35 steps + 2 s hold)", |b| {
        b.iter(|| sim::simulation_displacement(&links, &obj, &cfg).unwrap())
    });
    // The support point, the narrow phase's most asked question, on a 4 cm ball's exact
    // hull (the benchmark's largest kind of piece): rapier's scan and FastHull's.
    let r = 0.04;
    let ball = mesh::implicit::polygonise(
        |p| (p[0] * p[0] + p[1] * p[1] + (p[2] - r) * (p[2] - r)).sqrt() - r,
        [-r, -r, 0.0],
        [r, r, 2.0 * r],
        0.0015,
    );
    let ball = sim::ObjectShape::new(&ball, "ball", 0).unwrap();
    let poly = ball.shape().as_convex_polyhedron().unwrap().clone();
    let fast = sim::hull::FastHull::new(poly.clone());
    // 256 directions of a Fibonacci lattice.
    let dirs: Vec<Vector> = (0..256)
        .map(|i| {
            let z = 1.0 - (2 * i + 1) as f32 / 256.0;
            let a = i as f32 * 2.399_963;
            let s = (1.0 - z * z).sqrt();
            Vector::new(s * a.cos(), s * a.sin(), z)
        })
        .collect();
    let n = poly.points().len();
    g.bench_function(
        format!("256 support points, ball hull of {n} vertices, rapier's scan"),
        |b| {
            b.iter(|| {
                dirs.iter()
                    .map(|d| point_cloud_support_point_id(*d, poly.points()))
                    .sum::<usize>()
            })
        },
    );
    g.bench_function(
        format!("256 support points, ball hull of {n} vertices, FastHull"),
        |b| b.iter(|| dirs.iter().map(|d| fast.support_index(*d)).sum::<usize>()),
    );
    // The same over the open hand's link hulls (tens to a few hundred vertices each).
    let rig = sim::HandRig::new(mano::open_hand());
    let pieces: Vec<(
        rapier3d::parry::shape::ConvexPolyhedron,
        sim::hull::FastHull,
    )> = rig
        .hulls()
        .iter()
        .flatten()
        .filter_map(|h| h.as_shape::<sim::hull::FastHull>())
        .map(|f| (f.polyhedron().clone(), f.clone()))
        .collect();
    let sizes: Vec<usize> = pieces.iter().map(|(p, _)| p.points().len()).collect();
    eprintln!("the open hand's link hulls: {sizes:?} vertices");
    g.bench_function(
        format!(
            "256 support points on each of the hand's {} link hulls, rapier's scan",
            pieces.len()
        ),
        |b| {
            b.iter(|| {
                pieces
                    .iter()
                    .flat_map(|(p, _)| {
                        dirs.iter()
                            .map(|d| point_cloud_support_point_id(*d, p.points()))
                    })
                    .sum::<usize>()
            })
        },
    );
    g.bench_function(
        format!(
            "256 support points on each of the hand's {} link hulls, FastHull",
            pieces.len()
        ),
        |b| {
            b.iter(|| {
                pieces
                    .iter()
                    .flat_map(|(_, f)| dirs.iter().map(|d| f.support_index(*d)))
                    .sum::<usize>()
            })
        },
    );
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
