//! Seeded input generators: every backend sees the same inputs.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// The suite's one seed; a case derives its own stream from it and its name.
pub const SEED: u64 = 0x7961_6d61_7461; // "yamata"

pub fn rng(case: &str) -> Pcg64 {
    let h = case.bytes().fold(SEED, |h, b| h.wrapping_mul(0x100_0000_01b3).wrapping_add(u64::from(b)));
    Pcg64::seed_from_u64(h)
}

pub fn uniform_f32(rng: &mut Pcg64, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(lo..hi)).collect()
}

pub fn uniform_u32(rng: &mut Pcg64, n: usize, below: u32) -> Vec<u32> {
    (0..n).map(|_| rng.random_range(0..below)).collect()
}

/// Log-uniform in [lo, hi): densities and step sizes span decades.
pub fn log_uniform(rng: &mut impl Rng, lo: f64, hi: f64) -> f32 {
    (lo.ln() + rng.random::<f64>() * (hi.ln() - lo.ln())).exp() as f32
}
