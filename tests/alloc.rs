//! No allocation per frame: a sweep's allocation count does not grow with the number of frames
//! (STYLE: a counting-allocator test enforces this). One test binary of its own, because the
//! counting allocator is global.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use articulate::config::ModelConfig;
use articulate::frame::frame_index;
use articulate::model::{Priors, StickyHdpHmm};
use articulate::rng::seeded;
use articulate::synth::sticky_gaussian_hmm;

struct Counting;

thread_local! {
    // Per thread, so tests running in parallel do not count each other's allocations.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

fn count() {
    // try_with: the allocator may run while a thread's locals are being torn down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_of_one_sweep(n_frames: usize) -> usize {
    let chain = sticky_gaussian_hmm(1, n_frames, 5, 4, 0.95, 4.0);
    let config = ModelConfig {
        truncation: 12,
        ..ModelConfig::default()
    };
    let priors = Priors::from_config(&config, &[5.0; 4]).unwrap();
    let mut model = StickyHdpHmm::new(&config, priors).unwrap();
    let mut rng = seeded(2);
    model.initialize(&[&chain.data], &mut rng).unwrap();
    let mut labels = vec![Vec::new()];
    // Warm-up sweeps size every buffer.
    for _ in 0..3 {
        model.sweep(&[&chain.data], &mut labels, &mut rng).unwrap();
    }
    let before = allocations();
    model.sweep(&[&chain.data], &mut labels, &mut rng).unwrap();
    allocations() - before
}

#[test]
fn a_sweep_allocates_nothing_per_frame() {
    // Per-sweep work (θ draws on D x D matrices, the counts of step 3) allocates an amount that
    // depends on L, D and how many states hold frames, never on T: 8000 frames in a sweep stay
    // far below one allocation per frame, and 16x the frames adds at most the variation that
    // a different number of used states brings (a few matrices per state).
    let small = allocations_of_one_sweep(500);
    let large = allocations_of_one_sweep(8000);
    assert!(
        large < 60 * 12,
        "{large} allocations in a sweep of 8000 frames"
    );
    assert!(
        large.abs_diff(small) < 12 * 8,
        "allocations per sweep: {small} at T=500, {large} at T=8000"
    );
}

#[test]
fn messages_and_forward_sampling_allocate_nothing_once_sized() {
    use articulate::model::emission::{EmissionTable, padded};
    use articulate::model::messages::{MessageWorkspace, backward, sample_forward};
    use articulate::model::niw::Gaussian;
    use nalgebra::{DMatrix, DVector};
    let (d, l) = (4, 12);
    let p = padded(l);
    let mut table = EmissionTable::new(d, l);
    for k in 0..l {
        let g = Gaussian::new(
            DVector::from_element(d, k as f64),
            DMatrix::identity(d, d),
            k,
        )
        .unwrap();
        table.set_state(k, &g);
    }
    let mut pi = vec![0.0; p * p];
    let mut pi_t = vec![0.0; p * p];
    for j in 0..l {
        for k in 0..l {
            let v = if j == k { 0.9 } else { 0.1 / (l - 1) as f64 };
            pi[j * p + k] = v;
            pi_t[k * p + j] = v;
        }
    }
    let mut pi0 = vec![1.0 / l as f64; l];
    let ln_pi0: Vec<f64> = pi0.iter().map(|v: &f64| v.ln()).collect();
    pi0.resize(p, 0.0);
    let chain = sticky_gaussian_hmm(3, 8000, 5, d, 0.95, 4.0);
    let mut ws = MessageWorkspace::default();
    ws.reserve(8000, p);
    let mut z = vec![0u32; 8000];
    let mut rng = seeded(1);
    for n in [100usize, 8000] {
        let before = allocations();
        let ln_scale = backward(&table, &pi_t, &chain.data[..n * d], d, &mut ws);
        let ln_lik = sample_forward(
            &pi,
            &pi0,
            &ln_pi0,
            ln_scale,
            l,
            p,
            &ws,
            &mut z[..n],
            &mut rng,
        );
        assert_eq!(allocations() - before, 0, "T = {n}");
        assert!(ln_lik.is_finite());
    }
}

/// Allocations of each `Stage::push` of frames `from..to` of a synthetic stream with a window of
/// `seconds`, after pushing the frames before `from`: (pushes that ran no tick and allocated,
/// allocations per tick).
fn live_allocations(seconds: f64, from: usize, to: usize) -> (usize, f64) {
    use articulate::config::Config;
    use articulate::online::{FrameView, Stage, StreamModel};
    use articulate::synth::{SynthSpec, Synthetic};
    let s = Synthetic::generate(&SynthSpec::default());
    let mut config = Config::default();
    config.window.seconds = seconds;
    let rec = &s.recording;
    let mut model = StreamModel::new(std::sync::Arc::new(config), 0, rec.n_dims, None).unwrap();
    let mut values = vec![0f32; rec.n_dims];
    let mut out = Vec::with_capacity(64);
    let (mut allocating_pushes, mut tick_allocations, mut ticks) = (0, 0, 0);
    for t in 0..to {
        for (v, x) in values.iter_mut().zip(rec.frame(t)) {
            *v = *x as f32;
        }
        let frame = FrameView {
            sequence: frame_index(t),
            capture_ns: t as u64 * 16_666_667,
            values: &values,
        };
        let sweeps = model.stats().sweeps;
        let before = allocations();
        model.push(frame, &mut out).unwrap();
        let n = allocations() - before;
        out.clear();
        if t < from {
            continue;
        }
        if model.stats().sweeps == sweeps {
            allocating_pushes += usize::from(n > 0);
        } else {
            ticks += 1;
            tick_allocations += n;
        }
    }
    (
        allocating_pushes,
        tick_allocations as f64 / ticks.max(1) as f64,
    )
}

#[test]
fn a_live_frame_allocates_nothing_between_ticks_and_a_tick_what_its_state_count_needs() {
    // After the model started (20 s = 1200 frames) and the window filled, a frame that runs no
    // tick only joins the window: no allocation. A tick (2 sweeps, settling, a chunker step,
    // once a second a birth proposal) allocates about 2000 times at L = 30, nearly all in the
    // sweeps' θ draws (nalgebra's D x D temporaries, some 30 per state and sweep), the rest per
    // settled letter and chunker step, and a birth its per-window scratch (a few vectors sized
    // by the window): a count that does not grow with the window's length.
    let (pushes_20, per_tick_20) = live_allocations(20.0, 3000, 4200);
    let (pushes_40, per_tick_40) = live_allocations(40.0, 3600, 4800);
    eprintln!("allocations per tick: {per_tick_20:.0} (W = 20 s), {per_tick_40:.0} (W = 40 s)");
    assert_eq!(pushes_20 + pushes_40, 0, "pushes without a tick allocated");
    assert!(
        per_tick_40 < 1.5 * per_tick_20 + 50.0,
        "per tick: {per_tick_20} at W = 20 s, {per_tick_40} at W = 40 s"
    );
}
