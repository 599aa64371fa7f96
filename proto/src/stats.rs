//! Order statistics for reports, benchmarks and tests: one definition, so
//! every p50 and p95 shoal prints means the same thing.

/// The nearest-rank `q`-quantile of `values` (`q` in 0..=1: 0.5 is the
/// median, 1 the largest), which it sorts in place; NaN when there are none.
/// NaNs sort last, so they show at the top quantiles rather than hide.
pub fn percentile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let last = values.len() - 1;
    let i = (q.clamp(0.0, 1.0) * last as f64).round() as usize;
    values[i.min(last)]
}

#[cfg(test)]
mod tests {
    use super::percentile;

    #[test]
    fn nearest_rank_of_the_sorted_values() {
        let mut v = [5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(percentile(&mut v, 0.5), 3.0);
        assert_eq!(percentile(&mut v, 0.0), 1.0);
        assert_eq!(percentile(&mut v, 1.0), 5.0);
        assert_eq!(percentile(&mut v, 0.9), 5.0);
        assert_eq!(percentile(&mut v, 0.1), 1.0);
        assert!(percentile(&mut [], 0.5).is_nan());
        assert_eq!(percentile(&mut [7.0], 0.95), 7.0);
        assert_eq!(percentile(&mut [1.0, f64::NAN], 0.0), 1.0);
    }
}
