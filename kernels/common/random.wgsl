// common/random: counter-based random numbers, shared by every family that
// draws them (ray_march: pixels, sub-pixel offsets, backgrounds, march
// jitter; occupancy: cells and the points in them). A hash of an index
// needs no state between invocations, so a draw is the same on every
// backend and in the oracle (crates/reference/src/ray_march.rs mirrors
// these two functions bit for bit).

// PCG hash (Jarzynski & Olano 2020, "Hash Functions for GPU Rendering"):
// one step of PCG's LCG, then its RXS-M-XS output permutation.
fn pcg(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// Uniform in [0, 1) from the top 24 bits: every value is exact in f32 and
// 1 - 2^-24 is the largest, so the result never rounds up to 1.
fn unit_float(h: u32) -> f32 {
    return f32(h >> 8u) * (1.0 / 16777216.0);
}
