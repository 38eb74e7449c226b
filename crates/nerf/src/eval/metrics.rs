//! Image quality metrics of NeRF evaluations: MSE, PSNR and SSIM.
//!
//! All three return a [`MetricsError`] instead of panicking when the two
//! images differ in length or do not hold whole RGB pixels.

use super::MetricsError;

/// Length checks shared by the metrics: same length, non-empty, whole pixels.
fn check_pair(a: &[f32], b: &[f32]) -> Result<(), MetricsError> {
    if a.len() != b.len() {
        return Err(MetricsError::LengthMismatch {
            a: a.len(),
            b: b.len(),
        });
    }
    if a.is_empty() || !a.len().is_multiple_of(3) {
        return Err(MetricsError::NotRgb { len: a.len() });
    }
    Ok(())
}

fn mean_sq_diff(a: &[f32], b: &[f32], clamp: bool) -> f64 {
    let c = |x: f32| if clamp { x.clamp(0.0, 1.0) } else { x };
    let sum: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = f64::from(c(x)) - f64::from(c(y));
            d * d
        })
        .sum();
    sum / a.len() as f64
}

/// Mean squared error over all floats, on the raw (unclamped) values.
pub fn mse(a: &[f32], b: &[f32]) -> Result<f64, MetricsError> {
    check_pair(a, b)?;
    Ok(mean_sq_diff(a, b, false))
}

/// Squared error summed over the kept pixels' floats (`keep` one flag per
/// RGB pixel, a view's mask), and how many floats that is: a masked view's
/// share of a pooled MSE. Raw (unclamped) values, like [`mse`].
pub fn masked_squared_error(a: &[f32], b: &[f32], keep: &[bool]) -> Result<(f64, usize), MetricsError> {
    check_pair(a, b)?;
    if keep.len() * 3 != a.len() {
        return Err(MetricsError::Shape { len: a.len(), width: keep.len(), height: 1, expected: keep.len() * 3 });
    }
    let (mut sum, mut n) = (0.0, 0usize);
    for (i, _) in keep.iter().enumerate().filter(|(_, &k)| k) {
        for c in 3 * i..3 * i + 3 {
            let d = f64::from(a[c]) - f64::from(b[c]);
            sum += d * d;
        }
        n += 3;
    }
    Ok((sum, n))
}

/// PSNR in dB of a signal with peak 1: `-10 log10(mse)`. `mse == 0` gives
/// `f64::INFINITY` (identical images; callers print it as `inf`), a negative
/// or NaN `mse` gives NaN.
pub fn psnr_from_mse(mse: f64) -> f64 {
    -10.0 * mse.log10()
}

/// PSNR in dB with both images clamped to `[0, 1]` first, as instant-ngp and
/// nerfstudio do (so it can differ from `psnr_from_mse(mse(a, b))` when values
/// leave `[0, 1]`). Identical images give `f64::INFINITY`.
pub fn psnr(a: &[f32], b: &[f32]) -> Result<f64, MetricsError> {
    check_pair(a, b)?;
    Ok(psnr_from_mse(mean_sq_diff(a, b, true)))
}

/// Side of the SSIM window and its Gaussian sigma (Wang et al. 2004, sec.
/// III-C; skimage's `gaussian_weights=True` gives the same 11 taps).
const WINDOW: usize = 11;
const SIGMA: f64 = 1.5;
/// Stabilisers `C1 = (K1 L)^2`, `C2 = (K2 L)^2` with data range `L = 1`.
const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;

/// Normalised 1-D Gaussian of `k` taps centred on the window.
fn gaussian(k: usize) -> Vec<f64> {
    let centre = (k as f64 - 1.0) / 2.0;
    let w: Vec<f64> = (0..k)
        .map(|i| {
            let x = i as f64 - centre;
            (-x * x / (2.0 * SIGMA * SIGMA)).exp()
        })
        .collect();
    let sum: f64 = w.iter().sum();
    w.into_iter().map(|v| v / sum).collect()
}

/// Separable 'valid' correlation of a `w x h` plane with `wx` then `wy`.
fn filter_valid(plane: &[f64], w: usize, h: usize, wx: &[f64], wy: &[f64]) -> Vec<f64> {
    let (ow, oh) = (w - wx.len() + 1, h - wy.len() + 1);
    let mut rows = vec![0.0; ow * h];
    for y in 0..h {
        let src = &plane[y * w..(y + 1) * w];
        for x in 0..ow {
            rows[y * ow + x] = wx.iter().zip(&src[x..]).map(|(k, v)| k * v).sum();
        }
    }
    let mut out = vec![0.0; ow * oh];
    for y in 0..oh {
        for (j, k) in wy.iter().enumerate() {
            let src = &rows[(y + j) * ow..(y + j + 1) * ow];
            for (o, v) in out[y * ow..(y + 1) * ow].iter_mut().zip(src) {
                *o += k * v;
            }
        }
    }
    out
}

/// Mean SSIM (Wang et al. 2004, eq. 13) as NeRF papers report it, matching
/// `skimage.metrics.structural_similarity(gaussian_weights=True, sigma=1.5,
/// use_sample_covariance=False, data_range=1, channel_axis=-1)`: 11x11
/// Gaussian window, sigma 1.5, `K1 = 0.01`, `K2 = 0.03`, per channel over the
/// 'valid' region (windows fully inside the image, no padding), averaged over
/// pixels and channels. Inputs are clamped to `[0, 1]` like [`psnr`].
///
/// An image narrower or shorter than 11 px uses a window clamped to its size
/// on that axis (so a single window position there); skimage refuses those.
pub fn ssim(a: &[f32], b: &[f32], width: usize, height: usize) -> Result<f64, MetricsError> {
    check_pair(a, b)?;
    let expected = width.saturating_mul(height).saturating_mul(3);
    if a.len() != expected {
        return Err(MetricsError::Shape {
            len: a.len(),
            width,
            height,
            expected,
        });
    }
    let wx = gaussian(WINDOW.min(width));
    let wy = gaussian(WINDOW.min(height));
    let n = width * height;
    let mut total = 0.0;
    let mut count = 0usize;
    for c in 0..3 {
        let x: Vec<f64> = (0..n)
            .map(|i| f64::from(a[3 * i + c].clamp(0.0, 1.0)))
            .collect();
        let y: Vec<f64> = (0..n)
            .map(|i| f64::from(b[3 * i + c].clamp(0.0, 1.0)))
            .collect();
        let prod =
            |p: &[f64], q: &[f64]| -> Vec<f64> { p.iter().zip(q).map(|(u, v)| u * v).collect() };
        let f = |p: &[f64]| filter_valid(p, width, height, &wx, &wy);
        let (mx, my) = (f(&x), f(&y));
        let (mxx, myy, mxy) = (f(&prod(&x, &x)), f(&prod(&y, &y)), f(&prod(&x, &y)));
        for i in 0..mx.len() {
            let (ux, uy) = (mx[i], my[i]);
            // Biased (population) variances, as use_sample_covariance=False.
            let (vx, vy, vxy) = (mxx[i] - ux * ux, myy[i] - uy * uy, mxy[i] - ux * uy);
            total += ((2.0 * ux * uy + C1) * (2.0 * vxy + C2))
                / ((ux * ux + uy * uy + C1) * (vx + vy + C2));
        }
        count += mx.len();
    }
    Ok(total / count as f64)
}
