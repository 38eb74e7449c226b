//! Oracle for `kernels/primitives.wgsl`: element-wise fill and axpy, and
//! the f16 storage's packing.

/// The parameter blocks of `primitives::fill`, `primitives::axpy` and
/// `primitives::pack_half` (`n` elements; `value` / `a`), the device API's
/// own host types.
pub use yamata_kernels::primitives::{AxpyParams, FillParams, PackHalfParams};

/// `src` as IEEE binary16 pairs, the kernel's layout: `out[i]` holds
/// `src[2i]` in its low 16 bits and `src[2i + 1]` in its high 16 bits (0
/// past the end). Rounded to nearest even, as IEEE converts: NaN stays
/// NaN, a magnitude of 65520 or more becomes infinity. (The kernel may
/// round a finite value to the other neighbouring half; see
/// [`half_storage_bound`].)
pub fn pack_half(src: &[f32]) -> Vec<u32> {
    src.chunks(2).map(|pair| half_word(pair[0], pair.get(1).copied().unwrap_or(0.0))).collect()
}

/// One word of the packed layout: `lo` in the low 16 bits, `hi` in the high.
pub fn half_word(lo: f32, hi: f32) -> u32 {
    let bits = |v: f32| u32::from(half::f16::from_f32(v).to_bits());
    bits(lo) | (bits(hi) << 16)
}

/// The first `n` floats of a packed table, widened exactly (f16 -> f32
/// loses nothing).
pub fn unpack_half(packed: &[u32], n: usize) -> Vec<f32> {
    packed
        .iter()
        .flat_map(|&w| [w as u16, (w >> 16) as u16])
        .take(n)
        .map(|bits| half::f16::from_bits(bits).to_f32())
        .collect()
}

/// How far a stored half may be from the f32 it stores, for a finite `v`
/// with |v| < 65520 (beyond, the stored value is infinite): less than one
/// f16 ulp, whichever neighbour the device rounds to. An ulp is 2^-10 of
/// the value's binade, so at most 2^-10 |v|, and 2^-24 below the normal
/// range (|v| < 2^-14, f16's subnormals). (Between 65504 and 65520 the only
/// neighbour is 65504, at most 16 away: within the same 2^-10 |v|.)
pub fn half_storage_bound(v: f32) -> f64 {
    (f64::from(v).abs() * HALF_ULP).max(HALF_SUBNORMAL_SPACING)
}

/// One f16 ulp relative to the value (10 fraction bits): 2^-10.
pub const HALF_ULP: f64 = 1.0 / 1024.0;
/// The spacing of f16's subnormals (and the absolute bound below 2^-14): 2^-24.
pub const HALF_SUBNORMAL_SPACING: f64 = 1.0 / 16_777_216.0;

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
        assert_eq!(std::mem::size_of::<PackHalfParams>(), 8);
    }

    #[test]
    fn halves_round_to_nearest_and_keep_the_specials() {
        let src = [1.0, -2.0, 1.0 + 2f32.powi(-11), 1.0 + 3.0 * 2f32.powi(-11), 65504.0, 65519.0, 65520.0, -1e9, f32::NAN, 1e-8, 3e-8, -0.0, 0.5];
        let packed = pack_half(&src);
        assert_eq!(packed.len(), 7);
        // 1.0 = 0x3c00, -2.0 = 0xc000.
        assert_eq!(packed[0], 0x3c00 | (0xc000 << 16));
        let back = unpack_half(&packed, src.len());
        // Ties to even: 1 + 2^-11 -> 1, 1 + 3 2^-11 -> 1 + 2^-9.
        assert_eq!(back[2], 1.0);
        assert_eq!(back[3], 1.0 + 2f32.powi(-9));
        assert_eq!(&back[4..6], [65504.0, 65504.0]);
        assert_eq!(back[6], f32::INFINITY);
        assert_eq!(back[7], f32::NEG_INFINITY);
        assert!(back[8].is_nan());
        // Subnormal halves: 2^-24 apart.
        assert_eq!(back[9], 0.0);
        assert_eq!(back[10], 2f32.powi(-25) * 2.0);
        assert_eq!(back[11].to_bits(), (-0.0f32).to_bits());
        // The odd element's high half is zero.
        assert_eq!(packed[6] >> 16, 0);
        for (&v, &h) in src.iter().zip(&back).filter(|(v, _)| v.is_finite() && v.abs() < 65520.0) {
            assert!((f64::from(h) - f64::from(v)).abs() <= half_storage_bound(v), "{v} -> {h}");
        }
    }
}
