//! Oracle for `kernels/spherical_harmonics.wgsl`: the real spherical
//! harmonics direction encoding of tiny-cuda-nn (degree D = 1..=4 bands,
//! D^2 values), in f64.
//!
//! The values are the polynomials the kernel evaluates, written with the
//! kernel's expression structure over [`Tracked`] numbers, so each value
//! comes with what bounds an f32 evaluation of exactly that expression: the
//! longest chain of roundings and the sum of the magnitudes of all terms.
//! Input is taken as given (not normalised, as the kernel; see its header).
//!
//! The tests check the polynomials two independent ways, so a wrong
//! constant, sign or order cannot pass: against the general real SH formula
//! (associated Legendre functions with the Condon-Shortley phase, k = l^2 +
//! l + m) at random unit directions, and orthonormality of the basis over
//! the sphere by exact quadrature (Gauss-Legendre in z times the trapezoid
//! rule in the azimuth).


/// The parameter/element structs, owned by the kernel's typed module.
pub use yamata_kernels::spherical_harmonics::{ShParams};

/// Largest degree (number of bands) the kernel evaluates.
pub const MAX_DEGREE: u32 = 4;

/// Values per direction at `degree` bands.
pub fn width(degree: u32) -> usize {
    (degree * degree) as usize
}

/// A real number computed in f64, with what an error bound on an f32
/// evaluation of the same expression tree needs:
/// - `magnitude`: the tree evaluated on |leaves| with every subtraction
///   turned into an addition (sum of the absolute values of all terms);
/// - `roundings`: the most factors (1 + delta), |delta| <= u, that any
///   term of the expanded expression carries in its f32 evaluation (f32
///   constants carry one): a product's terms carry both operands' factors
///   and its own (k_a + k_b + 1), a sum's the larger of its operands' plus
///   its own (max(k_a, k_b) + 1). The computed result is the exact value
///   with every term so perturbed (Higham, ch. 3);
/// - `flush_sensitivity`: the sum over all operations (and inputs) of how
///   much an absolute perturbation of 1 in that operation's result moves
///   the final value (first order): the amplification of subnormal results
///   flushed to zero, each of which is an absolute error below f32's
///   smallest normal number.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tracked {
    pub value: f64,
    pub magnitude: f64,
    pub roundings: u32,
    pub flush_sensitivity: f64,
}

impl Tracked {
    /// An f32 input: exact, but it may itself be a subnormal that a device flushes.
    pub fn input(x: f64) -> Self {
        Self { value: x, magnitude: x.abs(), roundings: 0, flush_sensitivity: 1.0 }
    }

    /// A constant the kernel writes as an f32 literal: one rounding.
    pub fn constant(c: f64) -> Self {
        Self { value: c, magnitude: c.abs(), roundings: 1, flush_sensitivity: 0.0 }
    }

    /// A small integer literal (exact in f32).
    pub fn exact(c: f64) -> Self {
        Self { value: c, magnitude: c.abs(), roundings: 0, flush_sensitivity: 0.0 }
    }
}

impl std::ops::Mul for Tracked {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        Self {
            value: self.value * o.value,
            magnitude: self.magnitude * o.magnitude,
            roundings: self.roundings + o.roundings + 1,
            flush_sensitivity: self.flush_sensitivity * o.magnitude + o.flush_sensitivity * self.magnitude + 1.0,
        }
    }
}

impl std::ops::Add for Tracked {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            value: self.value + o.value,
            magnitude: self.magnitude + o.magnitude,
            roundings: self.roundings.max(o.roundings) + 1,
            flush_sensitivity: self.flush_sensitivity + o.flush_sensitivity + 1.0,
        }
    }
}

impl std::ops::Sub for Tracked {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self { value: self.value - o.value, ..self + o }
    }
}

/// Negation is exact.
impl std::ops::Neg for Tracked {
    type Output = Self;
    fn neg(self) -> Self {
        Self { value: -self.value, ..self }
    }
}

/// The encoding of one direction at `degree` (1..=4) bands, with the
/// kernel's expression structure (see `kernels/spherical_harmonics.wgsl`;
/// Rust evaluates `a * b * c` as `(a * b) * c`, as WGSL does). The
/// constants are tiny-cuda-nn's literals, digit for digit.
/// Degrees above 4 are evaluated as 4 (the kernel's polynomials stop there);
/// the cpu device refuses them.
#[allow(clippy::excessive_precision)]
pub fn encode_tracked(dir: [f64; 3], degree: u32) -> Vec<Tracked> {
    let [x, y, z] = dir.map(Tracked::input);
    let c = Tracked::constant;
    let n = Tracked::exact;
    let (xy, xz, yz) = (x * y, x * z, y * z);
    let (x2, y2, z2) = (x * x, y * y, z * z);
    let mut out = vec![c(0.282_094_791_773_878_14)];
    if degree >= 2 {
        out.push(c(-0.488_602_511_902_919_87) * y);
        out.push(c(0.488_602_511_902_919_87) * z);
        out.push(c(-0.488_602_511_902_919_87) * x);
    }
    if degree >= 3 {
        out.push(c(1.092_548_430_592_079_2) * xy);
        out.push(c(-1.092_548_430_592_079_2) * yz);
        out.push(c(0.946_174_695_757_559_97) * z2 - c(0.315_391_565_252_519_99));
        out.push(c(-1.092_548_430_592_079_2) * xz);
        out.push(c(0.546_274_215_296_039_59) * x2 - c(0.546_274_215_296_039_59) * y2);
    }
    if degree >= 4 {
        out.push(c(0.590_043_589_926_643_52) * y * (n(-3.0) * x2 + y2));
        out.push(c(2.890_611_442_640_553_8) * xy * z);
        out.push(c(0.457_045_799_464_465_72) * y * (n(1.0) - n(5.0) * z2));
        out.push(c(0.373_176_332_590_115_4) * z * (n(5.0) * z2 - n(3.0)));
        out.push(c(0.457_045_799_464_465_72) * x * (n(1.0) - n(5.0) * z2));
        out.push(c(1.445_305_721_320_276_9) * z * (x2 - y2));
        out.push(c(0.590_043_589_926_643_52) * x * (-x2 + n(3.0) * y2));
    }
    out
}

/// The values alone.
pub fn encode(dir: [f64; 3], degree: u32) -> Vec<f64> {
    encode_tracked(dir, degree).iter().map(|t| t.value).collect()
}

/// The encoding of `n` directions read at `dirs[s * in_stride ..][..3]`.
pub fn encode_batch(dirs: &[f32], n: usize, in_stride: usize, degree: u32) -> Vec<Vec<Tracked>> {
    (0..n)
        .map(|s| {
            let d = &dirs[s * in_stride..s * in_stride + 3];
            encode_tracked([f64::from(d[0]), f64::from(d[1]), f64::from(d[2])], degree)
        })
        .collect()
}

/// The real spherical harmonic Y_l^m at a unit direction from the general
/// formula, independent of the polynomials above:
/// `Y_l^m = sqrt(2) K_l^|m| P_l^|m|(z) {cos(m phi) | sin(|m| phi)}` for
/// m > 0 / m < 0 and `K_l^0 P_l^0(z)` for m = 0, with
/// `K_l^m = sqrt((2l+1)/(4 pi) (l-m)!/(l+m)!)` and `P_l^m` the associated
/// Legendre function including the Condon-Shortley phase (-1)^m.
pub fn real_sh_general(l: u32, m: i32, dir: [f64; 3]) -> f64 {
    let [x, y, z] = dir;
    let am = m.unsigned_abs();
    let factorial = |k: u32| (1..=k).map(f64::from).product::<f64>();
    let k = ((2 * l + 1) as f64 / (4.0 * std::f64::consts::PI) * factorial(l - am) / factorial(l + am)).sqrt();
    // P_l^m(z) / sin^m(theta): the polynomial part, so that the azimuthal
    // factor sin^m(theta) {cos, sin}(m phi) = {Re, Im}((x + i y)^m) needs no angle.
    let mut p_mm = if am % 2 == 1 { -1.0 } else { 1.0 };
    for j in 1..=am {
        p_mm *= f64::from(2 * j - 1);
    }
    let p = if l == am {
        p_mm
    } else {
        let mut prev = p_mm;
        let mut cur = z * f64::from(2 * am + 1) * p_mm;
        for ll in am + 2..=l {
            let next = (f64::from(2 * ll - 1) * z * cur - f64::from(ll + am - 1) * prev) / f64::from(ll - am);
            prev = cur;
            cur = next;
        }
        cur
    };
    // (x + i y)^|m|
    let (mut re, mut im) = (1.0, 0.0);
    for _ in 0..am {
        (re, im) = (re * x - im * y, re * y + im * x);
    }
    match m.cmp(&0) {
        std::cmp::Ordering::Equal => k * p,
        std::cmp::Ordering::Greater => std::f64::consts::SQRT_2 * k * p * re,
        std::cmp::Ordering::Less => std::f64::consts::SQRT_2 * k * p * im,
    }
}

/// Nodes and weights of n-point Gauss-Legendre quadrature on [-1, 1]
/// (Newton's method on P_n from the Chebyshev guesses): exact for
/// polynomials of degree < 2n.
pub fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            // (P_n(x), P_n'(x)) by the three-term recurrence.
            let legendre = |x: f64| {
                let (mut p0, mut p1) = (1.0, x);
                for k in 2..=n {
                    let k = k as f64;
                    (p0, p1) = (p1, ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k);
                }
                (p1, n as f64 * (x * p1 - p0) / (x * x - 1.0))
            };
            let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            for _ in 0..100 {
                let (p, dp) = legendre(x);
                let step = p / dp;
                x -= step;
                if step.abs() < 1e-16 {
                    break;
                }
            }
            let dp = legendre(x).1;
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

/// The Gram matrix `<Y_i, Y_j>` over the unit sphere of `basis` (a function
/// from a unit direction to `len` values), by Gauss-Legendre in z (`nz`
/// nodes) times the trapezoid rule in the azimuth (`nphi` nodes): exact for
/// products of band-limited functions of total degree < min(2 nz, nphi).
pub fn gram(basis: impl Fn([f64; 3]) -> Vec<f64>, len: usize, nz: usize, nphi: usize) -> Vec<Vec<f64>> {
    let mut g = vec![vec![0.0; len]; len];
    for (z, wz) in gauss_legendre(nz) {
        let s = (1.0 - z * z).max(0.0).sqrt();
        for k in 0..nphi {
            let phi = 2.0 * std::f64::consts::PI * k as f64 / nphi as f64;
            let w = wz * 2.0 * std::f64::consts::PI / nphi as f64;
            let v = basis([s * phi.cos(), s * phi.sin(), z]);
            for i in 0..len {
                for j in 0..len {
                    g[i][j] += w * v[i] * v[j];
                }
            }
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_unit(rng: &mut impl Rng) -> [f64; 3] {
        loop {
            let v: [f64; 3] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if n > 0.1 && n <= 1.0 {
                return v.map(|c| c / n);
            }
        }
    }

    #[test]
    fn polynomials_are_the_general_real_sh_in_tcnn_order() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        for _ in 0..1000 {
            let d = random_unit(&mut rng);
            let v = encode(d, 4);
            for l in 0..4u32 {
                for m in -(l as i32)..=(l as i32) {
                    let k = (l * l) as i32 + l as i32 + m;
                    let want = real_sh_general(l, m, d);
                    assert!((v[k as usize] - want).abs() < 1e-14, "l={l} m={m} at {d:?}: {} vs {want}", v[k as usize]);
                }
            }
        }
    }

    #[test]
    fn basis_is_orthonormal_on_the_sphere() {
        // Products have degree <= 6: 8 z nodes (exact to 15) and 16 azimuths (exact below 16).
        let g = gram(|d| encode(d, 4), 16, 8, 16);
        for (i, row) in g.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-12, "<Y_{i}, Y_{j}> = {v}");
            }
        }
    }

    #[test]
    fn orthonormality_catches_a_wrong_constant() {
        // The check above is sharp: Y_6 with its constant term off by 1e-6
        // relative already breaks <Y_0, Y_6> = 0 by ~1e-6, far above 1e-12.
        let g = gram(
            |d| {
                let mut v = encode(d, 4);
                v[6] -= 0.315_391_565_252_52 * 1e-6;
                v
            },
            16,
            8,
            16,
        );
        assert!(g[0][6].abs() > 1e-8, "{}", g[0][6]);
    }

    #[test]
    fn quadrature_is_exact_for_polynomials() {
        // Gauss-Legendre with 5 nodes integrates z^8 exactly (2/9).
        let q: f64 = gauss_legendre(5).iter().map(|&(x, w)| w * x.powi(8)).sum();
        assert!((q - 2.0 / 9.0).abs() < 1e-15, "{q}");
        let total: f64 = gauss_legendre(8).iter().map(|&(_, w)| w).sum();
        assert!((total - 2.0).abs() < 1e-14, "{total}");
    }

    #[test]
    fn lower_degrees_are_prefixes() {
        let d = [0.48, -0.6, 0.64];
        let full = encode(d, 4);
        for degree in 1..=4 {
            let v = encode(d, degree);
            assert_eq!(v.len(), width(degree));
            assert_eq!(v[..], full[..v.len()]);
        }
    }

    #[test]
    fn poles_and_axes_have_the_closed_form_values() {
        let c0 = 0.5 / std::f64::consts::PI.sqrt();
        let c1 = (3.0f64).sqrt() * c0;
        let v = encode([0.0, 0.0, 1.0], 4);
        assert!((v[0] - c0).abs() < 1e-16);
        assert!((v[2] - c1).abs() < 1e-15);
        // Only m = 0 terms survive on the z axis: Y_6 = sqrt(5)/(4 sqrt(pi)) * 2, Y_12 = sqrt(7)/(4 sqrt(pi)) * 2.
        assert!((v[6] - (5.0f64).sqrt() / (2.0 * std::f64::consts::PI.sqrt())).abs() < 1e-15);
        assert!((v[12] - (7.0f64).sqrt() / (2.0 * std::f64::consts::PI.sqrt())).abs() < 1e-15);
        for k in [1, 3, 4, 5, 7, 8, 9, 10, 11, 13, 14, 15] {
            assert_eq!(v[k], 0.0, "Y_{k} at the pole");
        }
        let v = encode([-1.0, 0.0, 0.0], 4);
        assert!((v[3] - c1).abs() < 1e-15);
    }

    #[test]
    fn tracking_counts_roundings_and_magnitudes() {
        // c * (x - y): magnitude |c| (|x| + |y|); each term c x carries the
        // constant's, the subtraction's and the product's rounding.
        let t = Tracked::constant(2.0) * (Tracked::input(1.0) - Tracked::input(3.0));
        assert_eq!(t.value, -4.0);
        assert_eq!(t.magnitude, 8.0);
        assert_eq!(t.roundings, 3);
        // c (x y): the constant's factor, x y's and the product's: 1 + 1 + 1.
        let xy = Tracked::input(0.5) * Tracked::input(0.25);
        assert_eq!((Tracked::constant(3.0) * xy).roundings, 3);
        // Flush sensitivity: the inputs and the subtraction (1 each) are
        // scaled by |c| = 2 in the product, which adds its own 1.
        assert_eq!(t.flush_sensitivity, 2.0 * 3.0 + 1.0);
    }

    #[test]
    fn parameter_block_is_32_bytes() {
        assert_eq!(std::mem::size_of::<ShParams>(), 32);
    }
}
