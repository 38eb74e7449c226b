//! Oracle for `kernels/reduce.wgsl`: the sum of an f32 array.

/// The parameter block of `reduce::sum` (`n` elements), the device API's own host type.
pub use yamata_kernels::reduce::SumParams;

/// A sum and what an error bound on an f32 reduction of it needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summation {
    /// `sum_i x_i`, see [`sum`].
    pub sum: f64,
    /// `sum_i |x_i|`: the scale of the rounding error of any f32 summation
    /// order (a tree of depth d errs by at most about `d * eps32 * abs_sum`).
    pub abs_sum: f64,
    /// Number of terms.
    pub terms: usize,
}

/// `sum_i x_i`, accurate to a few f64 ulp of the result.
///
/// Neumaier's compensated summation in f64: the running compensation keeps
/// the low-order bits each addition drops, so the error is about
/// `2 eps64 |sum| + n eps64^2 sum|x|` — far below any f32 error, whatever the
/// cancellation. Non-finite input gives the IEEE answer of the plain sum
/// (inf, -inf or NaN): f32 terms cannot overflow an f64 sum, so a non-finite
/// result only ever comes from non-finite input.
pub fn sum(values: &[f32]) -> f64 {
    let mut total = 0.0f64;
    let mut compensation = 0.0f64;
    for &v in values {
        let v = f64::from(v);
        let t = total + v;
        // Whichever operand is larger keeps its bits; the smaller one's lost
        // bits are exactly recovered by this subtraction.
        compensation += if total.abs() >= v.abs() {
            (total - t) + v
        } else {
            (v - t) + total
        };
        total = t;
    }
    if total.is_finite() {
        total + compensation
    } else {
        // The compensation of an infinite total is NaN; the total alone is right.
        total
    }
}

/// [`sum`] together with `sum |x_i|` and the number of terms.
pub fn summation(values: &[f32]) -> Summation {
    let abs_sum = values.iter().map(|&v| f64::from(v).abs()).sum();
    Summation {
        sum: sum(values),
        abs_sum,
        terms: values.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_sum_is_zero() {
        assert_eq!(sum(&[]), 0.0);
        assert_eq!(
            summation(&[]),
            Summation {
                sum: 0.0,
                abs_sum: 0.0,
                terms: 0
            }
        );
    }

    #[test]
    fn compensation_recovers_what_plain_f64_loses() {
        // 2^60 + 1 + (-2^60): plain f64 loses the 1, compensated keeps it.
        let big = 2f32.powi(60);
        let values = [big, 1.0, -big];
        let plain: f64 = values.iter().map(|&v| f64::from(v)).sum();
        assert_eq!(plain, 0.0);
        assert_eq!(sum(&values), 1.0);
        let s = summation(&values);
        assert_eq!(s.abs_sum, 2.0 * f64::from(big) + 1.0);
        assert_eq!(s.terms, 3);
    }

    #[test]
    fn many_small_terms_are_exact() {
        // 0.1f32 is exactly representable in f64; a million of them sum
        // exactly to 1e6 * that value, which a compensated f64 sum hits.
        let v = 0.1f32;
        let values = vec![v; 1_000_000];
        let want = 1e6 * f64::from(v);
        assert!((sum(&values) - want).abs() <= want * f64::EPSILON);
    }

    #[test]
    fn non_finite_input_propagates() {
        assert_eq!(sum(&[1.0, f32::INFINITY, 2.0]), f64::INFINITY);
        assert_eq!(sum(&[f32::NEG_INFINITY, 2.0]), f64::NEG_INFINITY);
        assert!(sum(&[f32::INFINITY, f32::NEG_INFINITY]).is_nan());
        assert!(sum(&[1.0, f32::NAN]).is_nan());
    }

    #[test]
    fn parameter_block_matches_the_wgsl_layout() {
        assert_eq!(std::mem::size_of::<SumParams>(), 4);
    }
}
