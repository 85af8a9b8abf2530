//! Transition-side draws of the weak-limit sticky HDP-HMM (Fox et al. 2011, blocked Gibbs
//! steps 3-5 and the hyperparameter appendix): Dirichlet draws in log space (the weak-limit
//! parameters γ/L and αβ_k are tiny, so plain Gamma draws underflow to 0), Chinese-restaurant
//! table counts m_jk, override counts w_j, and the Gamma/Beta hyperparameter updates.

use rand::Rng;
use rand::RngExt;
use rand_distr::{Beta, Binomial, Distribution, Gamma};
use statrs::function::gamma::ln_gamma;

/// ln G for G ~ Gamma(shape, 1), valid for any shape > 0 (tiny shapes included): for shape < 1,
/// G = G' U^{1/shape} with G' ~ Gamma(shape + 1), so ln G = ln G' + ln U / shape.
pub fn ln_gamma_draw<R: Rng + ?Sized>(shape: f64, rng: &mut R) -> f64 {
    debug_assert!(shape > 0.0, "gamma shape {shape}");
    if shape >= 1.0 {
        let g: f64 = Gamma::new(shape, 1.0).expect("shape >= 1").sample(rng);
        g.ln()
    } else {
        let g: f64 = Gamma::new(shape + 1.0, 1.0)
            .expect("shape + 1 >= 1")
            .sample(rng);
        // random::<f64>() is in [0, 1): use 1 − u ∈ (0, 1].
        let u = 1.0 - rng.random::<f64>();
        g.ln() + u.ln() / shape
    }
}

/// Draws ln p for p ~ Dir(params) into `ln_out` and p into `out` (entries may underflow to 0;
/// their logs stay finite). Parameters ≤ 0 are treated as the smallest positive f64.
pub fn dirichlet_ln<R: Rng + ?Sized>(
    params: &[f64],
    ln_out: &mut [f64],
    out: &mut [f64],
    rng: &mut R,
) {
    let mut best = f64::NEG_INFINITY;
    for (lo, &a) in ln_out.iter_mut().zip(params) {
        *lo = ln_gamma_draw(a.max(f64::MIN_POSITIVE), rng);
        best = best.max(*lo);
    }
    // One exp per entry: p_k = e^(ln g_k − best) / Σ, ln p_k = ln g_k − best − ln Σ.
    let mut sum = 0.0;
    for (lo, o) in ln_out.iter().zip(out.iter_mut()) {
        *o = (lo - best).exp();
        sum += *o;
    }
    let ln_norm = best + sum.ln();
    let inv = 1.0 / sum;
    for (lo, o) in ln_out.iter_mut().zip(out.iter_mut()) {
        *lo -= ln_norm;
        *o *= inv;
    }
}

/// The Dirichlet parameters of π_j's conditional (Fox et al. step 5):
/// αβ_k + n_jk, plus κ on the diagonal k = j (`sticky = Some(j)`; `None` for π₀).
pub fn transition_params(
    alpha: f64,
    beta: &[f64],
    kappa: f64,
    counts: &[u64],
    sticky: Option<usize>,
    out: &mut [f64],
) {
    for (k, (o, (&b, &n))) in out.iter_mut().zip(beta.iter().zip(counts)).enumerate() {
        *o = alpha * b + n as f64 + if sticky == Some(k) { kappa } else { 0.0 };
    }
}

/// ln p(counts | a) of one restaurant's customers with its dish probabilities integrated out (the
/// Dirichlet-multinomial of π_j or π₀): ln Γ(Σ_k a_k) − ln Γ(Σ_k a_k + n) + Σ_k (ln Γ(a_k + n_k) −
/// ln Γ(a_k)), a_k = αβ_k + κ δ_jk (`sticky = Some(j)`) + `prior[k]` (earlier customers, e.g. a
/// stream's memory).
pub fn ln_restaurant(
    (alpha, beta, kappa): (f64, &[f64], f64),
    counts: &[u64],
    sticky: Option<usize>,
    prior: Option<&[f64]>,
) -> f64 {
    let (mut sum_a, mut n_tot, mut acc) = (0.0, 0u64, 0.0);
    for (k, &n) in counts.iter().enumerate() {
        let a = (alpha * beta[k]
            + if sticky == Some(k) { kappa } else { 0.0 }
            + prior.map_or(0.0, |r| r[k]))
        .max(f64::MIN_POSITIVE);
        sum_a += a;
        n_tot += n;
        if n > 0 {
            acc += ln_gamma(a + n as f64) - ln_gamma(a);
        }
    }
    if n_tot > 0 {
        acc += ln_gamma(sum_a) - ln_gamma(sum_a + n_tot as f64);
    }
    acc
}

/// The override probability of restaurant j's table counts: ρ / (ρ + β_j (1 − ρ)), ρ = κ/(α+κ).
pub fn override_probability(alpha: f64, kappa: f64, beta_j: f64) -> f64 {
    let rho = kappa / (alpha + kappa);
    rho / (rho + beta_j * (1.0 - rho))
}

/// The number of tables m ~ CRT(n, c): customers i = 1..n sit at a new table with
/// probability c / (i − 1 + c) (the Antoniak distribution).
pub fn crt<R: Rng + ?Sized>(n: u64, c: f64, rng: &mut R) -> u64 {
    crt_after(0.0, n, c, rng)
}

/// The new tables of n customers who join `n_before` customers already seated (a rolling
/// posterior's memory, whose seating is fixed): customer i = 1..n sits at a new table with
/// probability c / (n_before + i − 1 + c). `n_before = 0` is [`crt`]; `n_before` may be
/// fractional (decayed counts).
pub fn crt_after<R: Rng + ?Sized>(n_before: f64, n: u64, c: f64, rng: &mut R) -> u64 {
    let mut m = 0;
    for i in 0..n {
        if rng.random::<f64>() * ((n_before + i as f64) + c) < c {
            m += 1;
        }
    }
    m
}

/// w ~ Binomial(m, p).
pub fn binomial<R: Rng + ?Sized>(m: u64, p: f64, rng: &mut R) -> u64 {
    if m == 0 || p <= 0.0 {
        return 0;
    }
    if p >= 1.0 {
        return m;
    }
    Binomial::new(m, p).expect("0 < p < 1").sample(rng)
}

/// A Gamma(shape, rate) draw.
pub fn gamma_rate<R: Rng + ?Sized>(shape: f64, rate: f64, rng: &mut R) -> f64 {
    Gamma::new(shape, 1.0 / rate)
        .expect("positive shape and rate")
        .sample(rng)
}

/// A Beta(a, b) draw.
pub fn beta_draw<R: Rng + ?Sized>(a: f64, b: f64, rng: &mut R) -> f64 {
    Beta::new(a, b).expect("positive parameters").sample(rng)
}

/// Resamples a DP concentration c from Gamma(a, b) given restaurants with `customers[j]`
/// customers and `tables` tables in total (Escobar & West / Teh et al. auxiliary variables:
/// r_j ~ Beta(c + 1, n_j), s_j ~ Bernoulli(n_j / (n_j + c)); c ~ Gamma(a + m − Σ s, b − Σ ln r)).
/// Used for α + κ (Fox et al. app.) with the sticky restaurants' customers.
pub fn resample_concentration<R: Rng + ?Sized>(
    c: f64,
    customers: &[u64],
    tables: u64,
    shape: f64,
    rate: f64,
    rng: &mut R,
) -> f64 {
    let mut sum_ln_r = 0.0;
    let mut sum_s = 0u64;
    for &n in customers.iter().filter(|&&n| n > 0) {
        let r = beta_draw(c + 1.0, n as f64, rng);
        sum_ln_r += r.max(f64::MIN_POSITIVE).ln();
        if rng.random::<f64>() * (n as f64 + c) < n as f64 {
            sum_s += 1;
        }
    }
    let shape = shape + tables as f64 - sum_s as f64;
    gamma_rate(shape.max(f64::MIN_POSITIVE), rate - sum_ln_r, rng)
}

/// Resamples the top-level concentration γ from Gamma(a, b) given m̄.. informative tables over
/// K̄ dishes in use (Escobar & West 1995): η ~ Beta(γ + 1, m̄..), then a two-component Gamma
/// mixture with odds (a + K̄ − 1) / (m̄.. (b − ln η)).
pub fn resample_gamma<R: Rng + ?Sized>(
    gamma: f64,
    tables: u64,
    dishes: u64,
    shape: f64,
    rate: f64,
    rng: &mut R,
) -> f64 {
    if tables == 0 {
        return gamma_rate(shape, rate, rng);
    }
    let eta = beta_draw(gamma + 1.0, tables as f64, rng).max(f64::MIN_POSITIVE);
    let rate_post = rate - eta.ln();
    let k = dishes as f64;
    let odds = (shape + k - 1.0) / (tables as f64 * rate_post);
    let pi_m = odds / (1.0 + odds);
    if rng.random::<f64>() < pi_m {
        gamma_rate(shape + k, rate_post, rng)
    } else {
        gamma_rate((shape + k - 1.0).max(f64::MIN_POSITIVE), rate_post, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    /// Exact CRT pmf by the recursion p(n, m) over Stirling numbers of the first kind:
    /// P(m | n, c) = s(n, m) c^m Γ(c) / Γ(c + n).
    fn crt_pmf(n: usize, c: f64) -> Vec<f64> {
        // Build by adding customers one at a time: new table w.p. c/(i+c).
        let mut p = vec![1.0];
        for i in 0..n {
            let mut next = vec![0.0; p.len() + 1];
            let pn = c / (i as f64 + c);
            for (m, &q) in p.iter().enumerate() {
                next[m + 1] += q * pn;
                next[m] += q * (1.0 - pn);
            }
            p = next;
        }
        p
    }

    #[test]
    fn table_counts_match_their_distribution() {
        // Reference pmf through unsigned Stirling numbers of the first kind, independently of the
        // sequential construction: |s(n, m)| c^m / (c)_n.
        let (n, c) = (12usize, 1.7);
        let mut s = vec![vec![0.0f64; n + 1]; n + 1];
        s[0][0] = 1.0;
        for i in 1..=n {
            for m in 1..=i {
                s[i][m] = s[i - 1][m - 1] + (i - 1) as f64 * s[i - 1][m];
            }
        }
        let rising: f64 = (0..n).map(|i| c + i as f64).product();
        let pmf: Vec<f64> = (0..=n)
            .map(|m| s[n][m] * c.powi(m as i32) / rising)
            .collect();
        let seq = crt_pmf(n, c);
        for m in 0..=n {
            assert!((pmf[m] - seq[m]).abs() < 1e-12);
        }
        let mut rng = seeded(5);
        let draws = 100_000;
        let mut counts = vec![0usize; n + 1];
        for _ in 0..draws {
            counts[crt(n as u64, c, &mut rng) as usize] += 1;
        }
        // Chi-square goodness of fit over cells with expected count >= 5.
        let mut chi2 = 0.0;
        let mut cells = 0;
        for m in 0..=n {
            let e = pmf[m] * draws as f64;
            if e >= 5.0 {
                chi2 += (counts[m] as f64 - e).powi(2) / e;
                cells += 1;
            }
        }
        // 99.9% quantile of chi-square with <= 12 dof is < 33.
        assert!(chi2 < 33.0, "chi2 {chi2} over {cells} cells: {counts:?}");
    }

    #[test]
    fn dirichlet_with_tiny_parameters_keeps_finite_logs_and_right_means() {
        let mut rng = seeded(8);
        let params = [1e-6, 2.0, 3.0, 5e-5];
        let (mut ln_p, mut p) = ([0.0; 4], [0.0; 4]);
        let mut mean = [0.0; 4];
        let n = 50_000;
        for _ in 0..n {
            dirichlet_ln(&params, &mut ln_p, &mut p, &mut rng);
            assert!(ln_p.iter().all(|l| l.is_finite()));
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            for k in 0..4 {
                mean[k] += p[k] / n as f64;
            }
        }
        let total: f64 = params.iter().sum();
        for k in 0..4 {
            let e = params[k] / total;
            let sd = (e * (1.0 - e) / (total + 1.0) / n as f64).sqrt();
            assert!(
                (mean[k] - e).abs() < 6.0 * sd + 1e-9,
                "E[p_{k}] {} vs {e}",
                mean[k]
            );
        }
    }

    #[test]
    fn transition_rows_centre_on_the_sticky_conditional_mean() {
        // E[π_j(k) | β, z] = (αβ_k + κδ_jk + n_jk) / (α + κ + n_j·): dropping κ moves the
        // diagonal mean from 0.6 to 0.2, far outside the tolerance.
        let (alpha, kappa) = (2.0, 8.0);
        let beta = [0.5, 0.3, 0.2];
        let counts = [1u64, 4, 0];
        let mut params = [0.0; 3];
        transition_params(alpha, &beta, kappa, &counts, Some(0), &mut params);
        let mut rng = seeded(14);
        let (mut ln_p, mut p, mut mean) = ([0.0; 3], [0.0; 3], [0.0; 3]);
        let n = 40_000;
        for _ in 0..n {
            dirichlet_ln(&params, &mut ln_p, &mut p, &mut rng);
            for k in 0..3 {
                mean[k] += p[k] / n as f64;
            }
        }
        let total = alpha + kappa + 5.0;
        let expect = [
            (alpha * 0.5 + kappa + 1.0) / total,
            (alpha * 0.3 + 4.0) / total,
            (alpha * 0.2) / total,
        ];
        for k in 0..3 {
            assert!(
                (mean[k] - expect[k]).abs() < 0.005,
                "E[pi_0({k})] {} vs {}",
                mean[k],
                expect[k]
            );
        }
        // The override probability: ρ/(ρ + β_j(1−ρ)) with ρ = κ/(α+κ) = 0.8.
        assert!((override_probability(alpha, kappa, 0.5) - 0.8 / (0.8 + 0.5 * 0.2)).abs() < 1e-15);
    }

    #[test]
    fn ln_gamma_draw_has_the_right_mean_for_small_and_large_shapes() {
        let mut rng = seeded(10);
        for shape in [0.3, 1.0, 4.5] {
            let n = 100_000;
            let mean: f64 = (0..n)
                .map(|_| ln_gamma_draw(shape, &mut rng).exp())
                .sum::<f64>()
                / n as f64;
            assert!(
                (mean / shape - 1.0).abs() < 0.02,
                "shape {shape}: mean {mean}"
            );
        }
    }

    #[test]
    fn concentration_resampling_concentrates_near_the_generating_value() {
        // Generate table counts from CRPs with c = 3 and check the posterior draws centre near it.
        let mut rng = seeded(12);
        let c_true = 3.0;
        let customers: Vec<u64> = (0..200).map(|i| 20 + (i % 30) as u64).collect();
        let tables: u64 = customers.iter().map(|&n| crt(n, c_true, &mut rng)).sum();
        let mut c = 0.5;
        let mut acc = 0.0;
        let iters = 3000;
        for it in 0..iters {
            c = resample_concentration(c, &customers, tables, 1.0, 0.01, &mut rng);
            if it >= 500 {
                acc += c;
            }
        }
        let mean = acc / (iters - 500) as f64;
        assert!((mean - c_true).abs() < 0.4, "posterior mean {mean}");
    }
}
