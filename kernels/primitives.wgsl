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

// Half-precision storage: pack_dst[i] holds src[2i] in its low 16 bits and
// src[2i+1] in its high 16 bits as IEEE binary16 (the last high half is 0
// when n is odd); the layout, the rounding and the specials are
// common/half's.
// #import common/half

struct PackHalfParams {
    n: u32,    // f32 values in pack_src
    pad: u32,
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
        var hi = 0.0;
        if (2u * i + 1u < n) {
            hi = pack_src[2u * i + 1u];
        }
        pack_dst[i] = half_pair(pack_src[2u * i], hi);
    }
}
