//! Oracle for `kernels/primitives.wgsl`: element-wise fill and axpy.

/// The parameter blocks of `primitives::fill` and `primitives::axpy`
/// (`n` elements; `value` / `a`), the device API's own host types.
pub use yamata_kernels::primitives::{AxpyParams, FillParams};

/// `out[i] = value` for every element of `out` (the kernel's `out[0..n]`).
pub fn fill(out: &mut [f32], value: f32) {
    out.fill(value);
}

/// `y_i = a x_i + y_i` in exact arithmetic, rounded once to f64, over the
/// common length of `x` and `y` (the kernel's `n`).
///
/// The product of two f32 is exact in f64 (24 + 24 significand bits <= 53),
/// so the only rounding is the f64 addition: the result is within half an
/// f64 ulp of the true value. A GPU computes `fma(a, x, y)` in f32, i.e. the
/// true value rounded once to f32 (0.5 f32 ulp), or an unfused multiply-add
/// (two roundings). Comparing against this f64 value measures exactly that
/// f32 error; rounding this value to f32 may in rare double-rounding cases be
/// one f32 ulp off the correctly rounded fma.
pub fn axpy(a: f32, x: &[f32], y: &[f32]) -> Vec<f64> {
    let a = f64::from(a);
    x.iter()
        .zip(y)
        .map(|(&x, &y)| a * f64::from(x) + f64::from(y))
        .collect()
}

/// `|a x_i| + |y_i|` per element: the magnitude an error bound on
/// [`axpy`] scales with (the result itself can cancel to zero).
pub fn axpy_magnitude(a: f32, x: &[f32], y: &[f32]) -> Vec<f64> {
    let a = f64::from(a);
    x.iter()
        .zip(y)
        .map(|(&x, &y)| (a * f64::from(x)).abs() + f64::from(y).abs())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_sets_every_element() {
        let mut out = vec![1.0f32; 5];
        fill(&mut out[..3], -2.5);
        assert_eq!(out, [-2.5, -2.5, -2.5, 1.0, 1.0]);
    }

    #[test]
    fn axpy_is_exact_where_f32_would_round() {
        // a*x = (1 + 2^-23)(1 - 2^-24) = 1 + 2^-24 - 2^-47 exactly (fits f64);
        // y = -1 leaves 2^-24 - 2^-47, where an unfused f32 multiply would
        // first round the product to 1 and return 0.
        let a = 1.0 + f32::EPSILON;
        let x = 1.0 - f32::EPSILON / 2.0;
        let got = axpy(a, &[x], &[-1.0]);
        assert_eq!(got, [2f64.powi(-24) - 2f64.powi(-47)]);
        assert_eq!(a * x - 1.0, 0.0);
    }

    #[test]
    fn axpy_uses_the_common_length() {
        assert_eq!(axpy(2.0, &[1.0, 2.0, 3.0], &[10.0, 20.0]), [12.0, 24.0]);
        assert_eq!(axpy_magnitude(-2.0, &[1.0], &[-3.0]), [5.0]);
    }

    #[test]
    fn parameter_blocks_match_the_wgsl_layout() {
        assert_eq!(std::mem::size_of::<FillParams>(), 8);
        assert_eq!(std::mem::size_of::<AxpyParams>(), 8);
    }
}
