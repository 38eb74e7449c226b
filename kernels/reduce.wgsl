// Sum of an f32 array: each invocation sums a grid-strided slice, the
// workgroup reduces those partial sums in workgroup memory (a tree: log2(W)
// levels), and one invocation per workgroup adds the group's sum into the
// result with a single float atomic. (On OpenCL 1.2 the atomic is a
// compare-exchange loop on the u32 bits; issued once per group, after the
// reduction in workgroup memory, it costs what a native atomic would.)
//
// The result must be zeroed before the dispatch.

override WORKGROUP_SIZE: u32 = 256u;

struct SumParams {
    n: u32,
}

@group(0) @binding(0) var<storage, read> sum_in: array<f32>;
@group(0) @binding(1) var<storage, read_write> sum_out: array<atomic<f32>>;
@group(0) @binding(2) var<uniform> sum_params: SumParams;

var<workgroup> partial: array<f32, WORKGROUP_SIZE>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn sum(@builtin(global_invocation_id) gid: vec3<u32>,
       @builtin(local_invocation_index) lid: u32,
       @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    var acc = 0.0;
    for (var i = gid.x; i < sum_params.n; i += stride) {
        acc += sum_in[i];
    }
    partial[lid] = acc;
    workgroupBarrier();
    // Tree reduction; WORKGROUP_SIZE is a power of two.
    for (var half = WORKGROUP_SIZE / 2u; half > 0u; half /= 2u) {
        if (lid < half) {
            partial[lid] += partial[lid + half];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        atomicAdd(&sum_out[0], partial[0]);
    }
}
