//! k-means clustering of frames (Lloyd's algorithm from k-means++ seeding; Arthur and
//! Vassilvitskii 2007), the start of the finite HMM baselines.

use rand::{Rng, RngExt};

fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// k-means++ (D²) seeding, then at most `iterations` Lloyd steps (an empty cluster keeps its
/// centre); the best of `restarts` runs by within-cluster sum of squares. Returns the K centres
/// and each frame's cluster. `frames` must be non-empty and K ≥ 1.
pub fn kmeans<R: Rng + ?Sized>(
    frames: &[&[f64]],
    n_clusters: usize,
    iterations: usize,
    restarts: usize,
    rng: &mut R,
) -> (Vec<Vec<f64>>, Vec<usize>) {
    let mut best: Option<(f64, Vec<Vec<f64>>, Vec<usize>)> = None;
    for _ in 0..restarts.max(1) {
        let (centres, assign) = lloyd(frames, seed_plus_plus(frames, n_clusters, rng), iterations);
        let inertia: f64 = frames
            .iter()
            .zip(&assign)
            .map(|(y, &a)| dist2(y, &centres[a]))
            .sum();
        if best.as_ref().is_none_or(|b| inertia < b.0) {
            best = Some((inertia, centres, assign));
        }
    }
    let (_, centres, assign) = best.expect("at least one run");
    (centres, assign)
}

/// k-means++ seeding: each next centre a frame drawn with probability ∝ its squared distance to
/// the nearest centre so far.
fn seed_plus_plus<R: Rng + ?Sized>(frames: &[&[f64]], k: usize, rng: &mut R) -> Vec<Vec<f64>> {
    let n = frames.len();
    let mut centres: Vec<Vec<f64>> = vec![frames[rng.random_range(0..n)].to_vec()];
    let mut nearest: Vec<f64> = frames.iter().map(|y| dist2(y, &centres[0])).collect();
    while centres.len() < k {
        let sum: f64 = nearest.iter().sum();
        let pick = if sum > 0.0 {
            let u = rng.random::<f64>() * sum;
            let mut acc = 0.0;
            nearest
                .iter()
                .position(|&w| {
                    acc += w;
                    u < acc
                })
                .unwrap_or(n - 1)
        } else {
            rng.random_range(0..n)
        };
        centres.push(frames[pick].to_vec());
        let c = centres.last().expect("just pushed");
        for (m, y) in nearest.iter_mut().zip(frames) {
            *m = m.min(dist2(y, c));
        }
    }
    centres
}

/// Lloyd's steps until no frame changes cluster (at most `iterations`, at least one).
fn lloyd(
    frames: &[&[f64]],
    mut centres: Vec<Vec<f64>>,
    iterations: usize,
) -> (Vec<Vec<f64>>, Vec<usize>) {
    let (k, d) = (centres.len(), frames[0].len());
    let mut assign = vec![usize::MAX; frames.len()];
    for _ in 0..iterations.max(1) {
        let mut changed = false;
        for (a, y) in assign.iter_mut().zip(frames) {
            let best = (0..k)
                .min_by(|&i, &j| dist2(y, &centres[i]).total_cmp(&dist2(y, &centres[j])))
                .expect("K >= 1");
            changed |= *a != best;
            *a = best;
        }
        if !changed {
            break;
        }
        let mut sums = vec![vec![0.0; d]; k];
        let mut counts = vec![0usize; k];
        for (&a, y) in assign.iter().zip(frames) {
            counts[a] += 1;
            sums[a].iter_mut().zip(y.iter()).for_each(|(s, v)| *s += v);
        }
        for c in 0..k {
            if counts[c] > 0 {
                centres[c] = sums[c].iter().map(|s| s / counts[c] as f64).collect();
            }
        }
    }
    (centres, assign)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    #[test]
    fn finds_separated_clusters_and_restarts_never_do_worse() {
        // Three tight clusters of 30 points on a line; one of them far away.
        let mut pts = Vec::new();
        for (c, centre) in [0.0, 1.0, 20.0].iter().enumerate() {
            for i in 0..30 {
                pts.push(vec![centre + 0.01 * i as f64, c as f64 * 0.001]);
            }
        }
        let frames: Vec<&[f64]> = pts.iter().map(Vec::as_slice).collect();
        let inertia = |c: &[Vec<f64>], a: &[usize]| -> f64 {
            frames.iter().zip(a).map(|(y, &k)| dist2(y, &c[k])).sum()
        };
        for seed in 0..20 {
            let (c1, a1) = kmeans(&frames, 3, 50, 1, &mut seeded(seed));
            let (c5, a5) = kmeans(&frames, 3, 50, 5, &mut seeded(seed));
            assert!(inertia(&c5, &a5) <= inertia(&c1, &a1) + 1e-12);
            // With restarts the three clusters are found: each block of 30 one label.
            for block in a5.chunks(30) {
                assert!(block.iter().all(|&a| a == block[0]), "seed {seed}: {a5:?}");
            }
            assert!(a5[0] != a5[30] && a5[30] != a5[60] && a5[0] != a5[60]);
        }
    }
}
