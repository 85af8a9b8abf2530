//! A full blocked Gibbs sweep of the sticky HDP-HMM over T ∈ {600, 6000, 60000}, L ∈ {20, 50},
//! D = 6, on an 8-state synthetic chain like the reference peer's; and with autoregressive states
//! (`sweep_ar`) on a 6-regime switching VAR chain like the autoregressive peer's, at T ∈ {6000,
//! 60000}, L ∈ {20, 50}, (D, r) ∈ {(6, 1), (12, 2)}.
//!
//! `cargo bench --bench sweep` (compare with pyhsmm's and pyhsmm-autoregressive's benchmarks of
//! the same chains, run at the same time: `scripts/peer_compare.sh`).

use std::time::Duration;

use articulate::config::{EmissionKind, ModelConfig};
use articulate::model::{Priors, StickyHdpHmm};
use articulate::reduce::column_variance;
use articulate::rng::seeded;
use articulate::synth::{sticky_gaussian_hmm, sticky_var_chain};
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

fn sweep_ar(c: &mut Criterion) {
    let mut group = c.benchmark_group("sweep_ar");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    for &(d, r) in &[(6usize, 1usize), (12, 2)] {
        let chain = sticky_var_chain(12345, 60_000, 6, d, r, 0.98);
        for &t in &[6000usize, 60_000] {
            for &l in &[20usize, 50] {
                let data = &chain.data[..t * d];
                let config = ModelConfig {
                    truncation: l,
                    emission: EmissionKind::Ar,
                    ar_lags: r,
                    ..ModelConfig::default()
                };
                let var = column_variance(data, d);
                let priors = Priors::from_config(&config, &var).unwrap();
                let mut model = StickyHdpHmm::from_config(&config, priors, &var, &[data]).unwrap();
                let mut rng = seeded(0);
                model.initialize(&[data], &mut rng).unwrap();
                let mut labels = vec![Vec::new()];
                for _ in 0..10 {
                    model.sweep(&[data], &mut labels, &mut rng).unwrap();
                }
                let id = BenchmarkId::new(format!("D{d}_r{r}_L{l}"), t);
                group.bench_with_input(id, &t, |b, _| {
                    b.iter(|| model.sweep(&[data], &mut labels, &mut rng).unwrap())
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, sweep, sweep_ar);
criterion_main!(benches);
