//! Reductions over results that never drop a NaN: `f64::max` returns the other operand when one
//! is NaN, so `fold(0.0, f64::max)` over a list holding a diverged trial's NaN reports the
//! largest finite value as if every trial were fine.

/// The largest of `values` (0 for none), or NaN when any value is NaN.
pub fn max_or_nan(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().fold(0.0, |m, x| if m.is_nan() || x.is_nan() { f64::NAN } else { m.max(x) })
}

#[cfg(test)]
mod tests {
    use super::max_or_nan;

    #[test]
    fn a_nan_anywhere_is_the_maximum() {
        assert_eq!(max_or_nan([]), 0.0);
        assert_eq!(max_or_nan([1.0, 3.0, 2.0]), 3.0);
        assert_eq!(max_or_nan([f64::INFINITY, 1.0]), f64::INFINITY);
        for values in [[f64::NAN, 1.0, 2.0], [1.0, f64::NAN, 2.0], [1.0, 2.0, f64::NAN]] {
            assert!(max_or_nan(values).is_nan(), "{values:?}");
        }
        // What the plain fold would say.
        assert_eq!([1.0, f64::NAN, 2.0].into_iter().fold(0.0, f64::max), 2.0);
    }
}
