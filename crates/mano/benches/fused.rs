//! The CPU hand pass (`mano::fused`) on the open hand: `cargo bench -p mano` (after
//! `eval "$(cargo xtask env)"`). The forward and the backward at one B = 1 TPGP
//! iteration's 41 poses (one thread) and at B = 64's 2 624 (rayon).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mano::fused::FusedHand;
use util::SplitMix;

/// `n` poses of 51 values: translations of a few centimetres, wrist turns up to 2 rad,
/// finger axis-angles up to 0.8 rad.
fn poses(n: usize) -> Vec<f64> {
    let mut rng = SplitMix(3);
    (0..n * 51)
        .map(|i| {
            let scale = match i % 51 {
                0..3 => 0.05,
                3..6 => 2.0,
                _ => 0.8,
            };
            scale * (2.0 * rng.uniform() - 1.0)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    // The allocator as the `tpgp` binary sets it: without it every output above
    // glibc's 32 MB mmap limit (B = 64's vertices, 41 MB) is page-faulted afresh on
    // each call, which measured 2.4× the forward's time.
    tensors::tune_allocator();
    let hand = FusedHand::new(mano::open_hand(), true)
        .expect("a valid model")
        .expect("the open hand has no pose blend shapes");
    let v = hand.num_vertices();
    let mut g = c.benchmark_group("fused");
    for n in [41, 656, 2624] {
        let p = poses(n);
        g.throughput(Throughput::Elements((n * v) as u64));
        g.bench_function(format!("forward, {n} poses"), |b| {
            b.iter(|| hand.forward::<f32>(&p))
        });
        let gv = vec![1.0f32; n * v * 3];
        let gj = vec![1.0f32; n * 16 * 3];
        g.bench_function(format!("backward, {n} poses"), |b| {
            b.iter(|| hand.backward::<f32>(&p, &gv, &gj))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
