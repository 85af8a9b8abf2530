//! One tick's slide of the daemon's window: push `tick_frames` reduced frames, settle the labels
//! `settle_frames` behind the newest, evict the oldest beyond W (the per-tick bookkeeping a
//! stream pays besides its sweeps).
//!
//! `cargo bench --bench window`: W in {300, 1200, 2400}, k = 4 dims, tick 6, settle 120 (the
//! defaults but W).

use std::hint::black_box;
use std::time::Duration;

use articulate::online::window::Window;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

const DIMS: usize = 4;
const TICK: usize = 6;
const SETTLE: usize = 120;

/// A full window of `w` frames, settled and evicted as in steady state.
fn full(w: usize) -> (Window, u64) {
    let mut win = Window::new(w, DIMS);
    let mut seq = 0u64;
    // Two windows' worth of frames: the window is full and has evicted for a while.
    while seq < 2 * w as u64 {
        let y = [seq as f64 * 0.01, 1.0, -1.0, 0.5];
        win.push(&y, (seq % 7) as u32, seq, seq * 16_666_667);
        seq += 1;
        if seq.is_multiple_of(TICK as u64) {
            win.settle(SETTLE, |_| {});
            win.evict();
        }
    }
    (win, seq)
}

fn bench_slide(c: &mut Criterion) {
    let mut group = c.benchmark_group("window_slide");
    group.throughput(Throughput::Elements(TICK as u64));
    for &w in &[300usize, 1200, 2400] {
        let (mut win, mut seq) = full(w);
        group.bench_function(BenchmarkId::new("tick", w), |b| {
            b.iter(|| {
                for _ in 0..TICK {
                    let y = [seq as f64 * 0.01, 1.0, -1.0, 0.5];
                    win.push(black_box(&y), (seq % 7) as u32, seq, seq * 16_666_667);
                    seq += 1;
                }
                let mut n = 0;
                win.settle(SETTLE, |s| n += s.sequence);
                win.evict();
                black_box(n)
            });
        });
        assert!(win.len() <= w + TICK, "the window stays bounded");
    }
    group.finish();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_slide
}
criterion_main!(benches);
