//! A full blocked Gibbs sweep of the sticky HDP-HMM over T ∈ {600, 6000, 60000}, L ∈ {20, 50},
//! D = 6, on an 8-state synthetic chain like the reference peer's.
//!
//! `cargo bench --bench sweep` (compare with pyhsmm's benchmark of the same chain, run at the
//! same time).

use std::time::Duration;

use articulate::config::ModelConfig;
use articulate::model::{Priors, StickyHdpHmm};
use articulate::reduce::column_variance;
use articulate::rng::seeded;
use articulate::synth::sticky_gaussian_hmm;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn sweep(c: &mut Criterion) {
    let mut group = c.benchmark_group("sweep");
    group
        .sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    let chain = sticky_gaussian_hmm(12345, 60_000, 8, 6, 0.95, 5.0);
    for &t in &[600usize, 6000, 60_000] {
        for &l in &[20usize, 50] {
            let data = &chain.data[..t * 6];
            let config = ModelConfig {
                truncation: l,
                ..ModelConfig::default()
            };
            let priors = Priors::from_config(&config, &column_variance(data, 6)).unwrap();
            let mut model = StickyHdpHmm::new(&config, priors).unwrap();
            let mut rng = seeded(0);
            model.initialize(&[data], &mut rng).unwrap();
            let mut labels = vec![Vec::new()];
            // Burn in so the timed sweeps see a settled model, as in a long run.
            for _ in 0..10 {
                model.sweep(&[data], &mut labels, &mut rng).unwrap();
            }
            group.bench_with_input(BenchmarkId::new(format!("L{l}"), t), &t, |b, _| {
                b.iter(|| model.sweep(&[data], &mut labels, &mut rng).unwrap())
            });
        }
    }
    group.finish();
}

criterion_group!(benches, sweep);
criterion_main!(benches);
