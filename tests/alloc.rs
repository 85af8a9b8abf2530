//! No allocation per frame: a sweep's allocation count does not grow with the number of frames
//! (STYLE: a counting-allocator test enforces this). One test binary of its own, because the
//! counting allocator is global.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use articulate::config::ModelConfig;
use articulate::model::synthetic::sticky_gaussian_hmm;
use articulate::model::{Priors, StickyHdpHmm};
use articulate::rng::seeded;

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
    pi0.resize(p, 0.0);
    let chain = sticky_gaussian_hmm(3, 8000, 5, d, 0.95, 4.0);
    let mut ws = MessageWorkspace::default();
    ws.reserve(8000, p);
    let mut z = vec![0u32; 8000];
    let mut rng = seeded(1);
    for n in [100usize, 8000] {
        let before = allocations();
        let ln_scale = backward(&table, &pi_t, &chain.data[..n * d], d, &mut ws);
        let ln_lik = sample_forward(&pi, &pi0, ln_scale, l, p, &ws, &mut z[..n], &mut rng);
        assert_eq!(allocations() - before, 0, "T = {n}");
        assert!(ln_lik.is_finite());
    }
}
