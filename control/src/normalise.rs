//! Normalised perturbation, eqs 50-51 of 000 (ERRATA 11).
//!
//! These are batch operations over a whole recorded series (they need its
//! minimum and maximum), used for reports and figures, never on the tick.

/// Eq 50: `(a_i − min a)/(max a − min a)`, in `[0, 1]`. A constant series maps to 0.
pub fn leader(series: &[f64]) -> Vec<f64> {
    let (lo, hi) = bounds(series);
    let span = hi - lo;
    series
        .iter()
        .map(|a| if span > 0.0 { (a - lo) / span } else { 0.0 })
        .collect()
}

/// Eq 51: `(a_i − max a)/(max a − min a)`, in `[−1, 0]`. A constant series maps to 0.
pub fn follower(series: &[f64]) -> Vec<f64> {
    let (lo, hi) = bounds(series);
    let span = hi - lo;
    series
        .iter()
        .map(|a| if span > 0.0 { (a - hi) / span } else { 0.0 })
        .collect()
}

fn bounds(series: &[f64]) -> (f64, f64) {
    series
        .iter()
        .filter(|a| a.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &a| {
            (lo.min(a), hi.max(a))
        })
}

#[cfg(test)]
mod tests {
    #[test]
    fn ranges_and_endpoints() {
        let a = [2.0, -1.0, 5.0, 0.5];
        let l = super::leader(&a);
        let f = super::follower(&a);
        assert_eq!(l, vec![0.5, 0.0, 1.0, 0.25]);
        assert_eq!(f, vec![-0.5, -1.0, 0.0, -0.75]);
        assert_eq!(super::leader(&[3.0, 3.0]), vec![0.0, 0.0]);
        assert!(super::follower(&[]).is_empty());
    }
}
