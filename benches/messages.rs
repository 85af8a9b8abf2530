//! The per-frame hot paths of a sweep, each alone: emission log-likelihood rows for all states,
//! the backward pass (emissions, exps and messages fused), and forward sampling, over
//! T = 6000 frames, L ∈ {20, 50}, D = 6.
//!
//! `cargo bench --bench messages`

use std::time::Duration;

use articulate::model::emission::{EmissionTable, padded};
use articulate::model::messages::{FlushSubnormals, MessageWorkspace, backward, sample_forward};
use articulate::model::niw::Gaussian;
use articulate::rng::seeded;
use articulate::synth::sticky_gaussian_hmm;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{DMatrix, DVector};
use rand::RngExt;

struct Setup {
    table: EmissionTable,
    pi: Vec<f64>,
    pi_t: Vec<f64>,
    pi0: Vec<f64>,
    data: Vec<f64>,
    l: usize,
}

fn setup(l: usize, n_frames: usize) -> Setup {
    let d = 6;
    let chain = sticky_gaussian_hmm(7, n_frames, 8, d, 0.95, 5.0);
    let mut rng = seeded(3);
    let mut table = EmissionTable::new(d, l);
    for k in 0..l {
        let mean = DVector::from_fn(d, |_, _| rng.random_range(-4.0..4.0));
        table.set_state(k, &Gaussian::new(mean, DMatrix::identity(d, d), k).unwrap());
    }
    let p = padded(l);
    let (mut pi, mut pi_t) = (vec![0.0; p * p], vec![0.0; p * p]);
    for j in 0..l {
        for k in 0..l {
            let v = if j == k { 0.95 } else { 0.05 / (l - 1) as f64 };
            pi[j * p + k] = v;
            pi_t[k * p + j] = v;
        }
    }
    let mut pi0 = vec![1.0 / l as f64; l];
    pi0.resize(p, 0.0);
    Setup {
        table,
        pi,
        pi_t,
        pi0,
        data: chain.data,
        l,
    }
}

fn hot_paths(c: &mut Criterion) {
    let mut group = c.benchmark_group("frames");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    let n = 6000;
    group.throughput(Throughput::Elements(n as u64));
    for l in [20usize, 50] {
        let s = setup(l, n);
        let p = padded(l);
        let mut row = vec![0.0; p];
        group.bench_with_input(BenchmarkId::new("emission_rows", l), &l, |b, _| {
            b.iter(|| {
                for y in s.data.chunks_exact(6) {
                    s.table.ln_lik_row(y, &mut row);
                }
                row[0]
            })
        });
        let mut ws = MessageWorkspace::default();
        group.bench_with_input(BenchmarkId::new("backward", l), &l, |b, _| {
            let _flush = FlushSubnormals::new();
            b.iter(|| backward(&s.table, &s.pi_t, &s.data, 6, &mut ws))
        });
        let ln_scale = backward(&s.table, &s.pi_t, &s.data, 6, &mut ws);
        let mut z = vec![0u32; n];
        let mut rng = seeded(1);
        let ln_pi0: Vec<f64> = s.pi0[..s.l].iter().map(|v| v.ln()).collect();
        group.bench_with_input(BenchmarkId::new("forward_sample", l), &l, |b, _| {
            let _flush = FlushSubnormals::new();
            b.iter(|| {
                sample_forward(
                    &s.pi, &s.pi0, &ln_pi0, ln_scale, s.l, p, &ws, &mut z, &mut rng,
                )
            })
        });
    }
    group.finish();
}

criterion_group!(benches, hot_paths);
criterion_main!(benches);
