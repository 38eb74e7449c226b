// Volume rendering along a ray, forward and backward (NeRF eq. 3; the seed
// slides' analytic gradient). One invocation per ray; rays are independent.
//
// Per ray with samples i = 1..N (sigma_i >= 0 density, c_i color, delta_i
// segment length, t_i distance):
//   alpha_i = 1 - exp(-sigma_i delta_i),  T_1 = 1,  T_{i+1} = T_i exp(-sigma_i delta_i)
//   C = sum_i T_i alpha_i c_i + T_final * background
//   opacity = 1 - T_final,  depth = sum_i T_i alpha_i t_i
// The march stops after the first sample that brings T below
// min_transmittance (early termination; 0 disables it). T_final is the
// transmittance after the last sample used.
//
// Backward, over exactly the samples the forward used:
//   dC/dc_i     = T_i alpha_i
//   dC/dsigma_i = delta_i (T_{i+1} c_i - S_i),  S_i = C - sum_{j<=i} T_j alpha_j c_j
// S_i is the suffix "everything after sample i" including the background
// term, got the cheap way from the forward's C (seed: "S = C_hat - color"),
// not by an O(N^2) sum.  d opacity/dsigma_i = delta_i T_final.
//   dL/dsigma_i = delta_i ((T_{i+1} c_i - S_i) . dL/dC + T_final dL/dopacity)
//   dL/dbackground = T_final dL/dC
//
// Non-finite input is propagated, not hidden: a NaN in a ray's samples makes
// that ray's outputs NaN (other rays are unaffected); sigma = +inf with
// delta > 0 is a fully opaque sample (finite output).

override WORKGROUP_SIZE: u32 = 64u;

// #import common/sample

struct RayResult {
    r: f32,
    g: f32,
    b: f32,
    opacity: f32,
    depth: f32,
    transmittance: f32,
    samples_used: u32,
    pad: u32,
}

struct RenderParams {
    n_rays: u32,
    min_transmittance: f32,
}

// alpha = 1 - exp(-x) without cancellation. For small x, 1 - exp(-x)
// subtracts two nearly equal numbers and multiplies exp's rounding error by
// exp(-x) / (1 - exp(-x)) ~ 1/x (100x at x = 0.01). Below x = 0.5 the Taylor
// series x - x^2/2! + x^3/3! - ... is used instead, in Horner form
// x (1 - x/2 (1 - x/3 (1 - ... (1 - x/10)))); the first omitted term is
// x^11/11! < 1.2e-11 relative at x = 0.5. From 0.5 up the amplification is
// at most 1.55.
fn alpha_of(x: f32) -> f32 {
    if (x < 0.5) {
        var h = 1.0 - x * (1.0 / 10.0);
        h = 1.0 - x * (1.0 / 9.0) * h;
        h = 1.0 - x * (1.0 / 8.0) * h;
        h = 1.0 - x * (1.0 / 7.0) * h;
        h = 1.0 - x * (1.0 / 6.0) * h;
        h = 1.0 - x * (1.0 / 5.0) * h;
        h = 1.0 - x * (1.0 / 4.0) * h;
        h = 1.0 - x * (1.0 / 3.0) * h;
        h = 1.0 - x * 0.5 * h;
        return x * h;
    }
    return 1.0 - exp(-x);
}

@group(0) @binding(0) var<storage, read> fw_samples: array<Sample>;
@group(0) @binding(1) var<storage, read> fw_rays: array<vec2<u32>>;      // (first sample, sample count)
@group(0) @binding(2) var<storage, read> fw_background: array<f32>;      // rgb per ray
@group(0) @binding(3) var<storage, read_write> fw_results: array<RayResult>;
@group(0) @binding(4) var<uniform> fw_params: RenderParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>,
           @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var ray = gid.x; ray < fw_params.n_rays; ray += stride) {
        let first = fw_rays[ray].x;
        let count = fw_rays[ray].y;
        var transmittance = 1.0;
        var color = vec3<f32>(0.0);
        var depth = 0.0;
        var used = 0u;
        for (var k = 0u; k < count; k++) {
            let s = fw_samples[first + k];
            let x = s.sigma * s.delta;
            let weight = transmittance * alpha_of(x);
            color += weight * vec3<f32>(s.r, s.g, s.b);
            depth += weight * s.t;
            transmittance *= exp(-x);
            used = k + 1u;
            if (transmittance < fw_params.min_transmittance) {
                break;
            }
        }
        let bg = vec3<f32>(fw_background[3u * ray], fw_background[3u * ray + 1u], fw_background[3u * ray + 2u]);
        color += transmittance * bg;
        fw_results[ray] = RayResult(color.x, color.y, color.z, 1.0 - transmittance, depth,
                                    transmittance, used, 0u);
    }
}

@group(0) @binding(0) var<storage, read> bw_samples: array<Sample>;
@group(0) @binding(1) var<storage, read> bw_rays: array<vec2<u32>>;
@group(0) @binding(2) var<storage, read> bw_results: array<RayResult>;
@group(0) @binding(3) var<storage, read> bw_grad_results: array<vec4<f32>>;  // (dL/dC rgb, dL/dopacity)
@group(0) @binding(4) var<storage, read_write> bw_grad_samples: array<vec4<f32>>; // (dL/dsigma, dL/dc rgb)
@group(0) @binding(5) var<storage, read_write> bw_grad_background: array<f32>;    // rgb per ray
@group(0) @binding(6) var<uniform> bw_params: RenderParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn backward(@builtin(global_invocation_id) gid: vec3<u32>,
            @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var ray = gid.x; ray < bw_params.n_rays; ray += stride) {
        let first = bw_rays[ray].x;
        let count = bw_rays[ray].y;
        let res = bw_results[ray];
        let used = min(res.samples_used, count);
        let color_final = vec3<f32>(res.r, res.g, res.b);
        let d_color = bw_grad_results[ray].xyz;
        let d_opacity = bw_grad_results[ray].w;
        var transmittance = 1.0;
        var accumulated = vec3<f32>(0.0);
        for (var k = 0u; k < used; k++) {
            let s = bw_samples[first + k];
            let c = vec3<f32>(s.r, s.g, s.b);
            let x = s.sigma * s.delta;
            let weight = transmittance * alpha_of(x);
            accumulated += weight * c;
            let t_next = transmittance * exp(-x);
            let suffix = color_final - accumulated;
            let d_sigma = s.delta * (dot(t_next * c - suffix, d_color) + res.transmittance * d_opacity);
            bw_grad_samples[first + k] = vec4<f32>(d_sigma, weight * d_color);
            transmittance = t_next;
        }
        // Samples past early termination did not contribute.
        for (var k = used; k < count; k++) {
            bw_grad_samples[first + k] = vec4<f32>(0.0);
        }
        let d_bg = res.transmittance * d_color;
        bw_grad_background[3u * ray] = d_bg.x;
        bw_grad_background[3u * ray + 1u] = d_bg.y;
        bw_grad_background[3u * ray + 2u] = d_bg.z;
    }
}
