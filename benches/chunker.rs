//! Separator-sweep throughput of the MDL chunker (letters per second).
//!
//! `cargo bench --bench chunker`: one Gibbs sweep (random scan, β = 1) and one type-based block
//! sweep over planted corpora of growing size, started from a converged-ish state (20 sweeps).

use std::hint::black_box;
use std::time::Duration;

use articulate::chunk::gibbs::{sweep, type_sweep};
use articulate::chunk::segmenter::Segmenter;
use articulate::config::ScanOrder;
use articulate::rng::seeded;
use criterion::{BatchSize, BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::RngExt;

/// Documents of 3-8 words from a 30-word lexicon over 20 letters (word length 2-6).
fn planted(n_letters: usize) -> Vec<Vec<u32>> {
    let mut rng = seeded(1);
    let lexicon: Vec<Vec<u32>> = (0..30)
        .map(|_| {
            let n = rng.random_range(2..7);
            (0..n).map(|_| rng.random_range(0..20)).collect()
        })
        .collect();
    let mut docs = Vec::new();
    let mut total = 0;
    while total < n_letters {
        let mut doc = Vec::new();
        for _ in 0..rng.random_range(3..9) {
            doc.extend_from_slice(&lexicon[rng.random_range(0..30)]);
        }
        total += doc.len();
        docs.push(doc);
    }
    docs
}

fn warmed(docs: &[Vec<u32>]) -> Segmenter {
    let mut rng = seeded(2);
    let mut seg = Segmenter::new(docs, true, |_| rng.random_bool(0.5));
    let mut sites = seg.free_sites();
    for _ in 0..20 {
        sweep(&mut seg, &mut sites, ScanOrder::Random, 1.0, &mut rng);
    }
    seg
}

fn bench_sweeps(c: &mut Criterion) {
    let mut group = c.benchmark_group("separator_sweep");
    for &n in &[10_000usize, 100_000] {
        let docs = planted(n);
        let base = warmed(&docs);
        let n_letters = base.letters().len() as u64;
        group.throughput(Throughput::Elements(n_letters));
        group.bench_with_input(BenchmarkId::new("gibbs", n), &base, |b, base| {
            let mut rng = seeded(3);
            b.iter_batched(
                || {
                    let seg = base.clone();
                    let sites = seg.free_sites();
                    (seg, sites)
                },
                |(mut seg, mut sites)| {
                    black_box(sweep(
                        &mut seg,
                        &mut sites,
                        ScanOrder::Random,
                        1.0,
                        &mut rng,
                    ))
                },
                BatchSize::LargeInput,
            );
        });
        group.bench_with_input(BenchmarkId::new("type_block", n), &base, |b, base| {
            let mut rng = seeded(4);
            b.iter_batched(
                || {
                    let seg = base.clone();
                    let sites = seg.free_sites();
                    (seg, sites)
                },
                |(mut seg, mut sites)| black_box(type_sweep(&mut seg, &mut sites, 1.0, &mut rng)),
                BatchSize::LargeInput,
            );
        });
    }
    group.finish();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4))
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_sweeps
}
criterion_main!(benches);
