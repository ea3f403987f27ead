//! Box-plot statistics: quartiles, Tukey whiskers and outliers, and percentiles.
//!
//! Non-finite values (NaN, ±inf) are dropped first. Quantiles are [`dlo_core::metrics::quantile`]:
//! linear interpolation between order statistics, the value at position `p · (n − 1)` of the
//! sorted data (NumPy's default `np.percentile(…, method="linear")`), the same as the evaluation's
//! error statistics.

use dlo_core::metrics::quantile;

/// Five-number summary plus Tukey whiskers of one box (see the module docs for the rules).
#[derive(Debug, Clone, PartialEq)]
pub struct BoxStats {
    /// Smallest finite value (an outlier if below `whisker_lo`).
    pub min: f64,
    /// First quartile (25th percentile, linear interpolation).
    pub q1: f64,
    /// Median (50th percentile, linear interpolation).
    pub median: f64,
    /// Third quartile (75th percentile, linear interpolation).
    pub q3: f64,
    /// Largest finite value (an outlier if above `whisker_hi`).
    pub max: f64,
    /// Lower whisker end: smallest value `≥ q1 − 1.5·IQR`, at most `q1`.
    pub whisker_lo: f64,
    /// Upper whisker end: largest value `≤ q3 + 1.5·IQR`, at least `q3`.
    pub whisker_hi: f64,
    /// Values below `whisker_lo` or above `whisker_hi`, ascending.
    pub outliers: Vec<f64>,
    /// Number of finite values the statistics were computed from.
    pub n: usize,
}

/// Box-plot statistics of the finite values in `values`; `None` when there is none.
///
/// Quartiles by linear interpolation (NumPy's default), Tukey whiskers at 1.5 IQR clipped to the
/// data, outliers beyond the whiskers; see the module docs.
pub fn box_stats(values: &[f64]) -> Option<BoxStats> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    let q1 = quantile(&sorted, 0.25);
    let median = quantile(&sorted, 0.5);
    let q3 = quantile(&sorted, 0.75);
    let iqr = q3 - q1;
    let lo_fence = q1 - 1.5 * iqr;
    let hi_fence = q3 + 1.5 * iqr;
    let whisker_lo = sorted
        .iter()
        .copied()
        .find(|&v| v >= lo_fence)
        .map_or(q1, |v| v.min(q1));
    let whisker_hi = sorted
        .iter()
        .rev()
        .copied()
        .find(|&v| v <= hi_fence)
        .map_or(q3, |v| v.max(q3));
    let outliers = sorted
        .iter()
        .copied()
        .filter(|&v| v < whisker_lo || v > whisker_hi)
        .collect();
    Some(BoxStats {
        min: sorted[0],
        q1,
        median,
        q3,
        max: sorted[sorted.len() - 1],
        whisker_lo,
        whisker_hi,
        outliers,
        n: sorted.len(),
    })
}

/// Percentile `p` in `[0, 1]` of the finite values of `values` (linear interpolation); `None`
/// when there is none.
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    Some(quantile(&sorted, p))
}

#[cfg(test)]
mod tests {
    use super::super::test_util::close;
    use super::*;

    #[test]
    fn stats_ten_values_with_one_high_outlier() {
        // sorted 1..=9, 100; n = 10, positions 2.25 / 4.5 / 6.75 (numpy: 3.25, 5.5, 7.75)
        let mut v: Vec<f64> = (1..=9).map(f64::from).collect();
        v.push(100.0);
        v.reverse();
        let s = box_stats(&v).unwrap();
        assert_eq!(s.n, 10);
        assert!(close(s.q1, 3.25), "q1 {}", s.q1);
        assert!(close(s.median, 5.5), "median {}", s.median);
        assert!(close(s.q3, 7.75), "q3 {}", s.q3);
        // IQR 4.5 → fences -3.5 and 14.5
        assert_eq!(s.whisker_lo, 1.0);
        assert_eq!(s.whisker_hi, 9.0);
        assert_eq!(s.outliers, vec![100.0]);
        assert_eq!((s.min, s.max), (1.0, 100.0));
    }

    #[test]
    fn stats_ignore_non_finite() {
        let v = [
            f64::NAN,
            2.0,
            f64::INFINITY,
            4.0,
            f64::NEG_INFINITY,
            1.0,
            3.0,
        ];
        let s = box_stats(&v).unwrap();
        assert_eq!(s.n, 4);
        // positions 0.75 / 1.5 / 2.25 of [1, 2, 3, 4]
        assert!(close(s.q1, 1.75));
        assert!(close(s.median, 2.5));
        assert!(close(s.q3, 3.25));
        assert_eq!((s.whisker_lo, s.whisker_hi), (1.0, 4.0));
        assert!(s.outliers.is_empty());
    }

    #[test]
    fn stats_negative_outlier_and_signed_data() {
        // sorted [-50, 0, 1, 2, 3, 4]; positions 1.25 / 2.5 / 3.75
        let s = box_stats(&[3.0, -50.0, 0.0, 4.0, 1.0, 2.0]).unwrap();
        assert!(close(s.q1, 0.25));
        assert!(close(s.median, 1.5));
        assert!(close(s.q3, 2.75));
        // IQR 2.5 → fences -3.5 and 6.5
        assert_eq!((s.whisker_lo, s.whisker_hi), (0.0, 4.0));
        assert_eq!(s.outliers, vec![-50.0]);
        assert_eq!(s.min, -50.0);
    }

    #[test]
    fn stats_outliers_on_both_sides() {
        // sorted [-20, 10, 11, 12, 13, 14, 15, 40]; n = 8, positions 1.75 / 3.5 / 5.25
        let s = box_stats(&[10.0, 11.0, 12.0, 13.0, 14.0, 15.0, -20.0, 40.0]).unwrap();
        assert!(close(s.q1, 10.75));
        assert!(close(s.median, 12.5));
        assert!(close(s.q3, 14.25));
        // IQR 3.5 → fences 5.5 and 19.5
        assert_eq!((s.whisker_lo, s.whisker_hi), (10.0, 15.0));
        assert_eq!(s.outliers, vec![-20.0, 40.0]);
    }

    #[test]
    fn stats_whisker_collapses_onto_box_edge() {
        // sorted [0, 0, 100 × 6]; q1 at position 1.75 = 75, q3 = 100, IQR 25, lower fence 37.5:
        // the smallest value ≥ 37.5 is 100 > q1, so the lower whisker sits on q1 and both zeros
        // are outliers (matplotlib does the same).
        let mut v = vec![0.0, 0.0];
        v.extend([100.0; 6]);
        let s = box_stats(&v).unwrap();
        assert!(close(s.q1, 75.0));
        assert_eq!(s.q3, 100.0);
        assert_eq!(s.whisker_lo, 75.0);
        assert_eq!(s.whisker_hi, 100.0);
        assert_eq!(s.outliers, vec![0.0, 0.0]);
    }

    #[test]
    fn stats_single_value_and_empty() {
        let s = box_stats(&[7.5]).unwrap();
        assert_eq!(
            (
                s.min,
                s.q1,
                s.median,
                s.q3,
                s.max,
                s.whisker_lo,
                s.whisker_hi
            ),
            (7.5, 7.5, 7.5, 7.5, 7.5, 7.5, 7.5)
        );
        assert_eq!(s.n, 1);
        assert!(s.outliers.is_empty());
        assert!(box_stats(&[]).is_none());
        assert!(box_stats(&[f64::NAN, f64::INFINITY]).is_none());
    }

    #[test]
    fn percentile_matches_numpy_linear() {
        let v = [15.0, 20.0, 35.0, 40.0, 50.0];
        // numpy: percentile(v, 40) = 29.0, percentile(v, 99) = 49.6
        assert!(close(percentile(&v, 0.4).unwrap(), 29.0));
        assert!(close(percentile(&v, 0.99).unwrap(), 49.6));
        assert_eq!(percentile(&v, 0.0), Some(15.0));
        assert_eq!(percentile(&v, 1.0), Some(50.0));
        assert_eq!(percentile(&[f64::NAN], 0.5), None);
    }
}
