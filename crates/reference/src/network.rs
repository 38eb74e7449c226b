//! Oracle for `kernels/network.wgsl`, the glue of the instant-NGP network:
//! sigma = exp(d_0) of the density MLP's output d, the color MLP's input
//! [SH(dir) | d], and the backward routing
//! dL/dd_k = dL/dcolor_in_{SH + k} + [k == 0] dL/dsigma exp(clamp(d_0, -15, 15)).

/// trunc_exp's backward clamp (nerfacc; redpill clamps at +-15 as well).
pub const EXP_CLAMP: f64 = 15.0;

/// `(sigma, color_in)` for `n` rows: `density_out` is n x `density_width`,
/// `sh` is n x `sh_width`, `color_in` is n x (`sh_width` + `density_width`).
pub fn forward(density_out: &[f32], sh: &[f32], density_width: usize, sh_width: usize) -> (Vec<f64>, Vec<f64>) {
    let n = density_out.len() / density_width.max(1);
    let width = sh_width + density_width;
    let mut sigma = Vec::with_capacity(n);
    let mut color_in = vec![0.0; n * width];
    for s in 0..n {
        sigma.push(f64::from(density_out[s * density_width]).exp());
        for k in 0..sh_width {
            color_in[s * width + k] = f64::from(sh[s * sh_width + k]);
        }
        for k in 0..density_width {
            color_in[s * width + sh_width + k] = f64::from(density_out[s * density_width + k]);
        }
    }
    (sigma, color_in)
}

/// dL/d(density_out), n x `density_width`.
pub fn backward(
    density_out: &[f32],
    d_sigma: &[f32],
    d_color_in: &[f32],
    density_width: usize,
    sh_width: usize,
) -> Vec<f64> {
    let n = density_out.len() / density_width.max(1);
    let width = sh_width + density_width;
    let mut d = vec![0.0; n * density_width];
    for s in 0..n {
        for k in 0..density_width {
            d[s * density_width + k] = f64::from(d_color_in[s * width + sh_width + k]);
        }
        let logit = f64::from(density_out[s * density_width]).clamp(-EXP_CLAMP, EXP_CLAMP);
        d[s * density_width] += f64::from(d_sigma[s]) * logit.exp();
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backward_is_the_derivative_of_forward_inside_the_clamp() {
        // L = g_sigma sigma + g . color_in; dL/dd by central differences.
        let d = [0.3f32, -1.0, 2.0];
        let sh = [0.5f32, 0.25];
        let (g_sigma, g_color) = (0.7f32, [0.1f32, -0.2, 0.4, 0.8, -0.6]);
        let loss = |d: &[f32]| {
            let (s, c) = forward(d, &sh, 3, 2);
            f64::from(g_sigma) * s[0] + c.iter().zip(g_color).map(|(a, b)| a * f64::from(b)).sum::<f64>()
        };
        let analytic = backward(&d, &[g_sigma], &g_color, 3, 2);
        for k in 0..3 {
            let h = 1e-3f32;
            let (mut up, mut down) = (d, d);
            up[k] += h;
            down[k] -= h;
            let numeric = (loss(&up) - loss(&down)) / f64::from(up[k] - down[k]);
            assert!((numeric - analytic[k]).abs() < 1e-5 * (1.0 + analytic[k].abs()), "k={k}: {numeric} vs {}", analytic[k]);
        }
        // Outside the clamp the gradient stops growing.
        let big = backward(&[100.0, 0.0, 0.0], &[1.0], &[0.0; 5], 3, 2);
        assert!((big[0] - EXP_CLAMP.exp()).abs() < 1e-6 * EXP_CLAMP.exp());
    }
}
