//! Throughput of the exact and grid SDFs: `cargo bench -p sdf` (after `eval "$(cargo xtask env)"`).
//! Reports queries per second on a YCB scan (16k faces) and on a procedural object.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sdf::grid::GridData;
use sdf::{ExactSdf, GridSdf};
use tch::{Device, Kind, Tensor};
use util::SplitMix;

fn points(exact: &ExactSdf, n: usize) -> Vec<[f64; 3]> {
    let (lo, hi) = exact.bounds();
    let mut rng = SplitMix(1);
    (0..n)
        .map(|_| rng.in_box(lo.map(|x| x - 0.02), hi.map(|x| x + 0.02)))
        .collect()
}

fn bench(c: &mut Criterion) {
    let ycb = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/ycb/019_pitcher_base.obj");
    let mut meshes = vec![(
        "procedural mug (6k faces)".to_owned(),
        sdf::objects::default_set(0)[6].mesh.clone(),
    )];
    if let Ok(m) = mesh::read(&ycb) {
        meshes.push((format!("YCB 019_pitcher_base ({} faces)", m.faces.len()), m));
    }
    let mut g = c.benchmark_group("sdf");
    for (name, m) in &meshes {
        let exact = ExactSdf::new(m, name).unwrap();
        let pts = points(&exact, 4096);
        g.throughput(Throughput::Elements(pts.len() as u64));
        g.bench_function(format!("exact, 1 thread, {name}"), |b| {
            b.iter(|| pts.iter().map(|p| exact.distance(*p)).sum::<f64>())
        });
        g.bench_function(format!("exact, rayon, {name}"), |b| {
            b.iter(|| exact.distance_many(&pts))
        });
        let grid = GridData::sample(&exact, 0.002, 0.02, None).unwrap();
        let t = GridSdf::new(&[&grid], Device::Cpu, Kind::Float).unwrap();
        let flat: Vec<f32> = pts.iter().flatten().map(|&x| x as f32).collect();
        let q = Tensor::from_slice(&flat).reshape([1, -1, 3]);
        g.bench_function(format!("grid 2 mm lookup, tch, {name}"), |b| {
            b.iter(|| t.lookup(&q).unwrap())
        });
        let qg = q.set_requires_grad(true);
        g.bench_function(format!("grid 2 mm lookup + backward, tch, {name}"), |b| {
            b.iter(|| {
                let v = t.lookup(&qg).unwrap().sum(Kind::Float);
                v.backward();
            })
        });
    }
    // One B = 1 TPGP iteration's lookup: 41 frames × 1 300 hand vertices.
    let exact = ExactSdf::new(&meshes[0].1, &meshes[0].0).unwrap();
    let grid = GridData::sample(&exact, 0.002, 0.02, None).unwrap();
    let t = GridSdf::new(&[&grid], Device::Cpu, Kind::Float).unwrap();
    let pts = points(&exact, 53_300);
    let flat: Vec<f32> = pts.iter().flatten().map(|&x| x as f32).collect();
    let q = Tensor::from_slice(&flat)
        .reshape([1, -1, 3])
        .set_requires_grad(true);
    g.throughput(Throughput::Elements(pts.len() as u64));
    g.bench_function("grid 2 mm lookup + backward, tch, 53 300 points", |b| {
        b.iter(|| {
            let v = t.lookup(&q).unwrap().sum(Kind::Float);
            v.backward();
        })
    });
    // A batch of 16 such iterations' lookups, one row each (the tensor path's copies and
    // elementwise passes weigh more here).
    let rows: Vec<&GridData> = vec![&grid; 16];
    let t16 = GridSdf::new(&rows, Device::Cpu, Kind::Float).unwrap();
    let flat16: Vec<f32> = (0..16).flat_map(|_| flat.iter().copied()).collect();
    let q16 = Tensor::from_slice(&flat16)
        .reshape([16, -1, 3])
        .set_requires_grad(true);
    g.throughput(Throughput::Elements(16 * pts.len() as u64));
    g.bench_function(
        "grid 2 mm lookup + backward, tch, 16 × 53 300 points",
        |b| {
            b.iter(|| {
                let v = t16.lookup(&q16).unwrap().sum(Kind::Float);
                v.backward();
            })
        },
    );
    g.throughput(Throughput::Elements(pts.len() as u64));
    g.bench_function(
        "grid 2 mm value and gradient, Rust loop, 53 300 points",
        |b| {
            b.iter(|| {
                pts.iter()
                    .map(|p| grid.value_and_gradient(*p).0)
                    .sum::<f64>()
            })
        },
    );
    let (lo, _) = exact.bounds();
    let mut rng = SplitMix(2);
    let near: Vec<[f64; 3]> = (0..53_300)
        .map(|_| rng.in_box(lo.map(|x| x + 0.01), lo.map(|x| x + 0.02)))
        .collect();
    g.bench_function(
        "grid 2 mm value and gradient, Rust loop, 53 300 points in 1 cm",
        |b| {
            b.iter(|| {
                near.iter()
                    .map(|p| grid.value_and_gradient(*p).0)
                    .sum::<f64>()
            })
        },
    );
    // What the planner's hand pass calls: the flat native lookup, values and gradients.
    let native = GridSdf::new(&[&grid], Device::Cpu, Kind::Float).unwrap();
    for (name, set) in [("in the box", &pts), ("in 1 cm", &near)] {
        let flat: Vec<f32> = set.iter().flatten().map(|&x| x as f32).collect();
        g.bench_function(
            format!("grid 2 mm evaluate_f32, 53 300 points {name}"),
            |b| b.iter(|| native.evaluate_f32(&flat, flat.len() / 3).unwrap()),
        );
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
