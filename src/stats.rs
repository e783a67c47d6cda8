//! Statistics for figures and reports: the paper's smoothing, bootstrap confidence intervals and
//! rliable's interquartile mean with stratified-bootstrap intervals.
//!
//! - [`ema`]: pandas' `Series.ewm(alpha=α).mean()` (its default `adjust=True`), which the
//!   paper's plots used with α = 0.3.
//! - [`bootstrap_mean_ci`]: percentile bootstrap interval of a mean.
//! - [`iqm`]: the interquartile mean, `scipy.stats.trim_mean(x, 0.25)`.
//! - [`stratified_bootstrap_iqm_ci`]: rliable's interval for the IQM of scores over tasks ×
//!   seeds: seeds resampled with replacement within each task, the IQM of all resampled scores
//!   taken each time, percentiles of those.
//!
//! Resampling draws from a seeded ChaCha8 stream, so intervals are reproducible.
//!
//! Not for: reading files or drawing (see `crate::figures`).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Exponentially weighted moving average with `adjust=True`: the mean of all values so far,
/// weighted `(1 − α)^age`.
pub fn ema(values: &[f64], alpha: f64) -> Vec<f64> {
    let decay = 1.0 - alpha;
    let (mut numerator, mut denominator) = (0.0, 0.0);
    values
        .iter()
        .map(|&x| {
            numerator = x + decay * numerator;
            denominator = 1.0 + decay * denominator;
            numerator / denominator
        })
        .collect()
}

pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// The interquartile mean: the mean after cutting `floor(n/4)` values from each end of the
/// sorted sample (`scipy.stats.trim_mean(x, 0.25)`).
pub fn iqm(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let cut = values.len() / 4;
    mean(&sorted[cut..sorted.len() - cut])
}

/// The `q`-quantile with linear interpolation between order statistics (numpy's default).
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let position = q * (sorted.len() - 1) as f64;
    let (low, high) = (position.floor() as usize, position.ceil() as usize);
    sorted[low] + (sorted[high] - sorted[low]) * (position - low as f64)
}

/// A two-sided percentile interval at `confidence` (0.95) from bootstrap statistics.
fn percentile_interval(statistics: &[f64], confidence: f64) -> (f64, f64) {
    let tail = (1.0 - confidence) / 2.0;
    (quantile(statistics, tail), quantile(statistics, 1.0 - tail))
}

/// Percentile bootstrap interval of the mean of `values`.
pub fn bootstrap_mean_ci(values: &[f64], resamples: usize, confidence: f64, seed: u64) -> (f64, f64) {
    if values.len() < 2 {
        let v = values.first().copied().unwrap_or(f64::NAN);
        return (v, v);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = values.len();
    let statistics: Vec<f64> = (0..resamples).map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64).collect();
    percentile_interval(&statistics, confidence)
}

/// rliable's stratified-bootstrap interval of the IQM over `scores[task][seed]`.
pub fn stratified_bootstrap_iqm_ci(scores: &[Vec<f64>], resamples: usize, confidence: f64, seed: u64) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let statistics: Vec<f64> = (0..resamples)
        .map(|_| {
            let resampled: Vec<f64> = scores.iter().flat_map(|task| (0..task.len()).map(|_| task[rng.random_range(0..task.len())]).collect::<Vec<_>>()).collect();
            iqm(&resampled)
        })
        .collect();
    percentile_interval(&statistics, confidence)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ema_matches_pandas_adjusted_weights() {
        // pandas: pd.Series([1, 0, 0, 1]).ewm(alpha=0.3).mean()
        //   = [1, 0.7/1.7, 0.49/2.19, (1 + 0.343)/2.533]
        let smoothed = ema(&[1.0, 0.0, 0.0, 1.0], 0.3);
        let expected = [1.0, 0.7 / 1.7, 0.49 / 2.19, 1.343 / 2.533];
        for (s, e) in smoothed.iter().zip(expected) {
            assert!((s - e).abs() < 1e-12, "{s} vs {e}");
        }
        assert_eq!(ema(&[], 0.3), Vec::<f64>::new());
    }

    #[test]
    fn iqm_trims_a_quarter_from_each_end() {
        // scipy.stats.trim_mean([10, 1, 2, 3, 4, 5, 6, -7], 0.25) = mean([2, 3, 4, 5]) = 3.5
        assert_eq!(iqm(&[10.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -7.0]), 3.5);
        // n = 5: floor(5/4) = 1 cut from each end.
        assert_eq!(iqm(&[0.0, 1.0, 2.0, 3.0, 100.0]), 2.0);
        // n = 3: nothing cut.
        assert_eq!(iqm(&[0.0, 1.0, 5.0]), 2.0);
    }

    #[test]
    fn quantile_interpolates_like_numpy() {
        // numpy.quantile([1, 2, 3, 4], [0.025, 0.5, 0.975]) = [1.075, 2.5, 3.925]
        let v = [4.0, 1.0, 3.0, 2.0];
        assert!((quantile(&v, 0.025) - 1.075).abs() < 1e-12);
        assert_eq!(quantile(&v, 0.5), 2.5);
        assert!((quantile(&v, 0.975) - 3.925).abs() < 1e-12);
    }

    #[test]
    fn bootstrap_intervals_cover_the_estimate_and_shrink_with_data() {
        let small: Vec<f64> = (0..5).map(|i| i as f64).collect();
        let large: Vec<f64> = (0..500).map(|i| (i % 5) as f64).collect();
        let (lo, hi) = bootstrap_mean_ci(&small, 2000, 0.95, 1);
        assert!(lo < 2.0 && 2.0 < hi && lo >= 0.0 && hi <= 4.0, "({lo}, {hi})");
        let (lo2, hi2) = bootstrap_mean_ci(&large, 2000, 0.95, 1);
        assert!(hi2 - lo2 < (hi - lo) / 5.0, "({lo2}, {hi2}) vs ({lo}, {hi})");
        // The sample mean's standard error here is sqrt(2 / 500) ≈ 0.063: a 95 % interval
        // about ±0.124 wide around 2.
        assert!((hi2 - lo2 - 2.0 * 1.96 * (2.0f64 / 500.0).sqrt()).abs() < 0.03, "({lo2}, {hi2})");
        assert_eq!(bootstrap_mean_ci(&[0.5], 100, 0.95, 1), (0.5, 0.5));
        assert_eq!(bootstrap_mean_ci(&small, 500, 0.95, 9), bootstrap_mean_ci(&small, 500, 0.95, 9), "seeded");
    }

    #[test]
    fn stratified_bootstrap_resamples_within_tasks() {
        // Every seed of a task scores the same: resampling within tasks cannot change the IQM.
        let constant_within = vec![vec![0.2; 5], vec![0.9; 5], vec![0.5; 5], vec![0.4; 5]];
        let point = iqm(&constant_within.concat());
        let (lo, hi) = stratified_bootstrap_iqm_ci(&constant_within, 500, 0.95, 3);
        assert!((lo - point).abs() < 1e-12 && (hi - point).abs() < 1e-12, "({lo}, {hi}) vs {point}");
        let varied = vec![vec![0.0, 0.1, 0.9, 1.0, 0.5], vec![0.3, 0.4, 0.6, 0.2, 0.8]];
        let (lo, hi) = stratified_bootstrap_iqm_ci(&varied, 2000, 0.95, 3);
        let point = iqm(&varied.concat());
        assert!(lo < point && point < hi, "({lo}, {hi}) vs {point}");
    }
}
