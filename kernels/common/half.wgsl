// common/half: IEEE binary16 pairs in a u32, the f16 storage's layout
// (issue 10; tiny-cuda-nn keeps its parameters in f16 and accumulates in
// f32), shared by the families that write it (primitives: pack_half; adam:
// update_half). Float j of a packed array is half j % 2 of word j / 2:
// pack2x16float's order, so a kernel reads it as
// unpack2x16float(word)[j % 2], widened to f32 exactly.
//
// A finite value in the f16 range is rounded (WGSL lets the device round
// either way: |h - v| < one f16 ulp, <= 2^-10 |v|, or < 2^-24 below the
// normal range 2^-14). pack2x16float leaves everything else undefined, so
// it is encoded here as IEEE round-to-nearest does: NaN stays NaN, and a
// magnitude of 65520 (65504, the largest half, plus half its ulp) or more,
// infinities included, becomes an infinity of its sign.

const HALF_MAX: f32 = 65504.0;
const HALF_OVERFLOW: f32 = 65520.0;
const HALF_INFINITY: u32 = 0x7c00u;
const HALF_NAN: u32 = 0x7e00u;
const HALF_SIGN: u32 = 0x8000u;

// The binary16 bits of v, in the low 16 bits.
fn half_bits(v: f32) -> u32 {
    if (!(v == v)) {
        return HALF_NAN;
    }
    if (abs(v) >= HALF_OVERFLOW) {
        return select(0u, HALF_SIGN, v < 0.0) | HALF_INFINITY;
    }
    // Values in (65504, 65520) round to 65504 under either rounding.
    return pack2x16float(vec2<f32>(clamp(v, -HALF_MAX, HALF_MAX), 0.0)) & 0xffffu;
}

// The word holding lo (low half) and hi (high half).
fn half_pair(lo: f32, hi: f32) -> u32 {
    return half_bits(lo) | (half_bits(hi) << 16u);
}
