// Element-wise primitives the NeRF pipeline needs.
//
// Every kernel here loops over the grid ("grid-stride"), so any number of
// workgroups covers any n: the host may cap the grid at the device's limit.

override WORKGROUP_SIZE: u32 = 256u;

struct FillParams {
    n: u32,
    value: f32,
}

struct AxpyParams {
    n: u32,
    a: f32,
}

@group(0) @binding(0) var<storage, read_write> fill_out: array<f32>;
@group(0) @binding(1) var<uniform> fill_params: FillParams;

// out[i] = value
@compute @workgroup_size(WORKGROUP_SIZE)
fn fill(@builtin(global_invocation_id) gid: vec3<u32>,
        @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var i = gid.x; i < fill_params.n; i += stride) {
        fill_out[i] = fill_params.value;
    }
}

@group(0) @binding(0) var<storage, read> axpy_x: array<f32>;
@group(0) @binding(1) var<storage, read_write> axpy_y: array<f32>;
@group(0) @binding(2) var<uniform> axpy_params: AxpyParams;

// y[i] = a * x[i] + y[i]   (BLAS saxpy; fused where the device fuses)
@compute @workgroup_size(WORKGROUP_SIZE)
fn axpy(@builtin(global_invocation_id) gid: vec3<u32>,
        @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var i = gid.x; i < axpy_params.n; i += stride) {
        axpy_y[i] = fma(axpy_params.a, axpy_x[i], axpy_y[i]);
    }
}

// Half-precision storage (issue 10; tiny-cuda-nn keeps its parameters in
// f16 and accumulates in f32): pack_dst[i] holds src[2i] in its low 16 bits
// and src[2i+1] in its high 16 bits as IEEE binary16 (pack2x16float's
// order; the last high half is 0 when n is odd), so a kernel reads float j
// as unpack2x16float(pack_dst[j / 2])[j % 2], widened to f32 exactly.
//
// A finite value in the f16 range is rounded (WGSL lets the device round
// either way: |h - v| < one f16 ulp, < 2^-10 |v|, or < 2^-24 below the
// normal range 2^-14). pack2x16float leaves everything else undefined, so
// it is encoded here as IEEE round-to-nearest does: NaN stays NaN, and a
// magnitude of 65520 (65504, the largest half, plus half its ulp) or more,
// infinities included, becomes an infinity of its sign.

struct PackHalfParams {
    n: u32,    // f32 values in pack_src
    pad: u32,
}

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

@group(0) @binding(0) var<storage, read> pack_src: array<f32>;
@group(0) @binding(1) var<storage, read_write> pack_dst: array<u32>;
@group(0) @binding(2) var<uniform> pack_params: PackHalfParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn pack_half(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(num_workgroups) groups: vec3<u32>) {
    let n = pack_params.n;
    let pairs = n / 2u + (n & 1u);
    let stride = groups.x * WORKGROUP_SIZE;
    for (var i = gid.x; i < pairs; i += stride) {
        var hi = 0u;
        if (2u * i + 1u < n) {
            hi = half_bits(pack_src[2u * i + 1u]);
        }
        pack_dst[i] = half_bits(pack_src[2u * i]) | (hi << 16u);
    }
}
