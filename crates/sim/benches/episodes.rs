//! Time of one lift (GSR) episode and one SD run, single-threaded: `cargo bench -p sim`.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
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
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
