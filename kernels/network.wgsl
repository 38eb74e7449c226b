// The glue of the instant-NGP network (Mueller et al. 2022, section 5.4):
//
//   position -> hash grid (32) -> density MLP (32 -> 64 -> 16) -> d
//   sigma = trunc_exp(d_0)                        (exp forward; see below)
//   color MLP input = [ SH(direction) (16) | d (16) ] (32) -> rgb
//
// Forward writes sigma and the color MLP's input; backward routes the color
// MLP's input gradient back to the density MLP's output and adds sigma's:
//   dL/dd_k = dL/dcolor_in_{16+k} + [k == 0] dL/dsigma * exp(clamp(d_0, -15, 15))
// trunc_exp's backward clamps the exponent (nerfacc's trunc_exp; redpill
// clamps the logit at +-15 too): an exploding density logit early in
// training then cannot produce an infinite gradient.

override WORKGROUP_SIZE: u32 = 128u;
override DENSITY_WIDTH: u32 = 16u;
override SH_WIDTH: u32 = 16u;

// trunc_exp_grad: sigma's clamped gradient.
// #import common/trunc_exp

struct GlueParams {
    n: u32,
}

@group(0) @binding(0) var<storage, read> fw_density_out: array<f32>;   // n x DENSITY_WIDTH
@group(0) @binding(1) var<storage, read> fw_sh: array<f32>;            // n x SH_WIDTH
@group(0) @binding(2) var<storage, read_write> fw_sigma: array<f32>;   // n
@group(0) @binding(3) var<storage, read_write> fw_color_in: array<f32>; // n x (SH_WIDTH + DENSITY_WIDTH)
@group(0) @binding(4) var<uniform> fw_params: GlueParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>,
           @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let width = SH_WIDTH + DENSITY_WIDTH;
    for (var s = gid.x; s < fw_params.n; s += stride) {
        fw_sigma[s] = exp(fw_density_out[s * DENSITY_WIDTH]);
        for (var k = 0u; k < SH_WIDTH; k++) {
            fw_color_in[s * width + k] = fw_sh[s * SH_WIDTH + k];
        }
        for (var k = 0u; k < DENSITY_WIDTH; k++) {
            fw_color_in[s * width + SH_WIDTH + k] = fw_density_out[s * DENSITY_WIDTH + k];
        }
    }
}

@group(0) @binding(0) var<storage, read> bw_density_out: array<f32>;     // n x DENSITY_WIDTH
@group(0) @binding(1) var<storage, read> bw_d_sigma: array<f32>;         // n
@group(0) @binding(2) var<storage, read> bw_d_color_in: array<f32>;      // n x (SH_WIDTH + DENSITY_WIDTH)
@group(0) @binding(3) var<storage, read_write> bw_d_density_out: array<f32>; // n x DENSITY_WIDTH
@group(0) @binding(4) var<uniform> bw_params: GlueParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn backward(@builtin(global_invocation_id) gid: vec3<u32>,
            @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let width = SH_WIDTH + DENSITY_WIDTH;
    for (var s = gid.x; s < bw_params.n; s += stride) {
        for (var k = 0u; k < DENSITY_WIDTH; k++) {
            bw_d_density_out[s * DENSITY_WIDTH + k] = bw_d_color_in[s * width + SH_WIDTH + k];
        }
        bw_d_density_out[s * DENSITY_WIDTH] += bw_d_sigma[s] * trunc_exp_grad(bw_density_out[s * DENSITY_WIDTH]);
    }
}
