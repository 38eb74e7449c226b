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
