// The occupancy grid: which cells of the scene's box can hold density, so
// the marcher skips the rest (instant-ngp, Mueller et al. 2022, appendix
// E.2). The oracle is crates/reference/src/occupancy.rs; the host side
// crates/nerf/src/march/occupancy.rs.
//
// One update (every 16 training steps):
//   sample_cells: n cells, the first n_uniform drawn uniformly (or, with
//     sequential = 1, cells first_cell + k: the "all cells" sweep of the
//     first 256 steps), the rest drawn among the occupied cells (up to
//     MAX_TRIES uniform draws until one hits a set bit, as instant-ngp);
//     a uniformly jittered point in each, in the unit cube of the box.
//   (the host runs the density network on the points)
//   splat_max: tmp[cell] = max(tmp[cell], sigma step), the optical
//     thickness of one minimal step (the marcher's unit); NaN counts as 0.
//     Non-negative f32 compare like their u32 bits, so an integer atomicMax
//     on the bits is a float max.
//   decay: grid[c] = max(decay grid[c], tmp[c]); tmp[c] = 0 (every cell: a
//     cell not sampled this time fades by `decay`).
//   (the host sums the grid on the device)
//   bitfield: bit c set iff grid[c] > min(threshold, sum / n_cells).

override WORKGROUP_SIZE: u32 = 64u;

const MAX_TRIES: u32 = 16u;

struct GridParams {
    // Work items: samples (sample_cells, splat_max), cells (decay), or
    // 32-cell words (bitfield).
    n: u32,
    res: u32,
    n_uniform: u32,
    sequential: u32,
    first_cell: u32,
    seed: u32,
    decay: f32,
    threshold: f32,
    step_size: f32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

// #import common/random

@group(0) @binding(0) var<storage, read> sc_bits: array<u32>;
@group(0) @binding(1) var<storage, read_write> sc_cells: array<u32>;
@group(0) @binding(2) var<storage, read_write> sc_positions: array<f32>;  // xyz per sample, unit cube
@group(0) @binding(3) var<uniform> sc_params: GridParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn sample_cells(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let p = sc_params;
    let cells = p.res * p.res * p.res;
    for (var k = gid.x; k < p.n; k += stride) {
        var h = pcg(p.seed ^ pcg(k));
        var cell = 0u;
        if (p.sequential == 1u) {
            cell = (p.first_cell + k) % cells;
        } else {
            cell = h % cells;
            if (k >= p.n_uniform) {
                // Rejection sampling of an occupied cell; the last draw
                // stands if none hit.
                for (var i = 0u; i < MAX_TRIES; i++) {
                    if (((sc_bits[cell >> 5u] >> (cell & 31u)) & 1u) == 1u) {
                        break;
                    }
                    h = pcg(h);
                    cell = h % cells;
                }
            }
        }
        sc_cells[k] = cell;
        let c = vec3<u32>(cell % p.res, (cell / p.res) % p.res, cell / (p.res * p.res));
        let h1 = pcg(h ^ 0x68e31da4u);
        let h2 = pcg(h1);
        let h3 = pcg(h2);
        let jitter = vec3<f32>(unit_float(h1), unit_float(h2), unit_float(h3));
        let x = (vec3<f32>(c) + jitter) / f32(p.res);
        for (var a = 0u; a < 3u; a++) {
            sc_positions[3u * k + a] = x[a];
        }
    }
}

@group(0) @binding(0) var<storage, read> sm_cells: array<u32>;
@group(0) @binding(1) var<storage, read> sm_sigma: array<f32>;
@group(0) @binding(2) var<storage, read_write> sm_tmp: array<atomic<u32>>;  // f32 bits
@group(0) @binding(3) var<uniform> sm_params: GridParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn splat_max(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var k = gid.x; k < sm_params.n; k += stride) {
        var v = sm_sigma[k] * sm_params.step_size;
        // NaN fails every comparison; +inf is clamped to the largest float.
        if (!(v > 0.0)) {
            v = 0.0;
        }
        v = min(v, 3.4028235e38);
        atomicMax(&sm_tmp[sm_cells[k]], bitcast<u32>(v));
    }
}

@group(0) @binding(0) var<storage, read_write> dc_tmp: array<u32>;  // f32 bits
@group(0) @binding(1) var<storage, read_write> dc_grid: array<f32>;
@group(0) @binding(2) var<uniform> dc_params: GridParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn decay(@builtin(global_invocation_id) gid: vec3<u32>,
         @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var c = gid.x; c < dc_params.n; c += stride) {
        dc_grid[c] = max(dc_grid[c] * dc_params.decay, bitcast<f32>(dc_tmp[c]));
        dc_tmp[c] = 0u;
    }
}

@group(0) @binding(0) var<storage, read> bf_grid: array<f32>;
@group(0) @binding(1) var<storage, read> bf_sum: array<f32>;
@group(0) @binding(2) var<storage, read_write> bf_bits: array<u32>;
@group(0) @binding(3) var<uniform> bf_params: GridParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn bitfield(@builtin(global_invocation_id) gid: vec3<u32>,
            @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let cells = bf_params.res * bf_params.res * bf_params.res;
    let limit = min(bf_params.threshold, bf_sum[0] / f32(cells));
    for (var w = gid.x; w < bf_params.n; w += stride) {
        var word = 0u;
        for (var b = 0u; b < 32u; b++) {
            let c = 32u * w + b;
            if (c < cells && bf_grid[c] > limit) {
                word |= 1u << b;
            }
        }
        bf_bits[w] = word;
    }
}
