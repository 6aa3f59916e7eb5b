//! What the integrity checks cost: the checksum's throughput over a file-sized buffer
//! (a default benchmark is about 25 MB, a full one 80 MB, read once per open).
//!
//! `cargo bench -p util`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn checksum(c: &mut Criterion) {
    let data: Vec<u8> = (0..64u64 << 20)
        .map(|i| ((i * 2_654_435_761) >> 13) as u8)
        .collect();
    let mut g = c.benchmark_group("checksum");
    g.throughput(Throughput::Bytes(data.len() as u64));
    g.sample_size(10);
    g.bench_function("64 MiB in memory", |b| {
        b.iter(|| util::checksum(&mut data.as_slice()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, checksum);
criterion_main!(benches);
