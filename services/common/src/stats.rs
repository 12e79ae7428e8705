//! Order statistics for the benchmark tables and the services' timing reports.
//!
//! Two rank rules are in use, each named for what it does, so a figure keeps the
//! definition it was published with:
//! - [`quantile`]: the classic nearest rank, the ⌈q·n⌉-th smallest value (the benchmarks'
//!   tables and JSON);
//! - [`rounded_rank`]: the value at index round((n−1)·q) of the sorted samples (the VO's,
//!   the planner's and the renderer's timing figures).

/// The `q`-quantile (0..=1) of `v` by nearest rank (the ⌈q·n⌉-th smallest); NaN when empty.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let s = sorted(v);
    let rank = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len());
    s[rank - 1]
}

/// The median by nearest rank ([`quantile`] at 0.5).
pub fn median(v: &[f64]) -> f64 {
    quantile(v, 0.5)
}

/// The value at index round((n−1)·q) of `v` sorted (q clamped to 0..=1); NaN when empty.
pub fn rounded_rank(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    rounded_rank_sorted(&sorted(v), q)
}

/// [`rounded_rank`] of samples already in ascending order (no copy).
pub fn rounded_rank_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

/// Arithmetic mean; NaN when empty.
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 }
}

fn sorted(v: &[f64]) -> Vec<f64> {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(median(&v), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&[3.0], 0.99), 3.0);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn rounded_rank_rule() {
        let v: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        // index round(99 · 0.5) = 50 (rounds half away from zero) → the 51st smallest.
        assert_eq!(rounded_rank(&v, 0.5), 51.0);
        assert_eq!(rounded_rank(&v, 0.99), 99.0);
        assert_eq!(rounded_rank(&v, 2.0), 100.0);
        assert_eq!(rounded_rank(&[4.0, 1.0, 2.0], 0.0), 1.0);
        assert!(rounded_rank(&[], 0.5).is_nan());
        assert_eq!(mean(&[1.0, 2.0, 6.0]), 3.0);
    }
}
