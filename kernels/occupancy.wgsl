// The occupancy grid: which cells of the scene's box can hold density, so
// the marcher skips the rest (instant-ngp, Mueller et al. 2022, appendix
// E.2). The oracle is crates/reference/src/occupancy.rs; the host side
// crates/nerf/src/march/occupancy.rs.
//
// Cascades (instant-ngp's nested grids for aabb_scale > 1): K grids of
// res^3 cells, cascade k covering the box shrunk around its centre by
//   s_k = 2^(k - (K - 1)),
// so the last cascade is the whole box and each one is twice the size of
// the one inside it. Cell c of all K res^3 cells is cell c % res^3 of
// cascade c / res^3 (cell = x + res (y + res z) within a cascade). K = 1 is
// the single grid over the box.
//
// One update (every 16 training steps):
//   sample_cells: n cells of the K res^3, the first n_uniform drawn
//     uniformly (or, with sequential = 1, cells first_cell + k: the "all
//     cells" sweep of the first 256 steps), the rest drawn among the
//     occupied cells (up to MAX_TRIES uniform draws until one hits a set
//     bit, as instant-ngp); a uniformly jittered point in each, in the
//     unit cube of the box: u = (1 - s_k) / 2 + s_k (c + jitter) / res.
//   (the host runs the density network on the points)
//   splat_max: tmp[cell] = max(tmp[cell], sigma step), the optical
//     thickness of one minimal step (the marcher's unit) in every cascade;
//     NaN counts as 0. Non-negative f32 compare like their u32 bits, so an
//     integer atomicMax on the bits is a float max.
//   decay: grid[c] = max(decay grid[c], tmp[c]); tmp[c] = 0 (every cell: a
//     cell not sampled this time fades by `decay`).
//   (the host sums the grid, all cascades, on the device)
//   bitfield: bit c of cascade k set iff
//       grid[c] > min(threshold 2^-k, sum / (K res^3)):
//     denser than the mean density, or thicker than `threshold` over the
//     2^k minimal steps the cone-stepped march takes there (instant-ngp's
//     scalbnf(MIN_CONE_STEPSIZE, level) for cascade k). For K = 1, the
//     single grid's min(threshold, mean). instant-ngp scales the mean by
//     2^-k too and takes it over cascade 0 alone; measured on the built-in
//     unbounded capture, that kept the barely trained air of the outer
//     cascades occupied (48 samples per ray against 20 with one grid), and
//     cascade 0's mean (the objects and the ground) culled the thin sky
//     dome in the last cascade for good; a mean over all cascades without
//     the same unit culled all of cascade 0 at the first update (2
//     cascades: every value of cascade 0 below the outer cascade's).
//   bitfield_pool, for k = 1 .. K-1 in turn: a cell of cascade k that lies
//     inside cascade k-1 (the central res/2 cells per axis) is also set if
//     any of the 8 cells of cascade k-1 it covers is (instant-ngp's
//     bitfield_max_pool), so a coarse cell is empty only if everything
//     finer inside it is: the march may test a coarser cascade.
//   bitfield_mip, for m = 1 .. mips in turn: mip level m of every cascade
//     (common/bitfield), each cell the max pool of the 8 of level m - 1
//     it covers, so a mip cell is empty only if all its 2^m per axis cells
//     are: the march leaves an empty block of them in one step instead of
//     one cell at a time.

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
    // K (0 counts as 1).
    cascades: u32,
    // The cascade bitfield_pool writes (1 .. K-1).
    level: u32,
    pad: u32,
}

fn n_cascades(p: GridParams) -> u32 {
    return max(p.cascades, 1u);
}

// s_k of the header: cascade k's size relative to the box (exact).
fn cascade_scale(k: u32, p: GridParams) -> f32 {
    return ldexp(1.0, i32(k) - i32(n_cascades(p) - 1u));
}

// #import common/random
// #import common/bitfield

@group(0) @binding(0) var<storage, read> sc_bits: array<u32>;
@group(0) @binding(1) var<storage, read_write> sc_cells: array<u32>;
@group(0) @binding(2) var<storage, read_write> sc_positions: array<f32>;  // xyz per sample, unit cube
@group(0) @binding(3) var<uniform> sc_params: GridParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn sample_cells(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let p = sc_params;
    let per_cascade = p.res * p.res * p.res;
    let cells = per_cascade * n_cascades(p);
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
        let local = cell % per_cascade;
        let s = cascade_scale(cell / per_cascade, p);
        let c = vec3<u32>(local % p.res, (local / p.res) % p.res, local / (p.res * p.res));
        let h1 = pcg(h ^ 0x68e31da4u);
        let h2 = pcg(h1);
        let h3 = pcg(h2);
        let jitter = vec3<f32>(unit_float(h1), unit_float(h2), unit_float(h3));
        let x = 0.5 * (1.0 - s) + s * ((vec3<f32>(c) + jitter) / f32(p.res));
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
        let cell = sm_cells[k];
        var v = sm_sigma[k] * sm_params.step_size;
        // NaN fails every comparison; +inf is clamped to the largest float.
        if (!(v > 0.0)) {
            v = 0.0;
        }
        v = min(v, 3.4028235e38);
        atomicMax(&sm_tmp[cell], bitcast<u32>(v));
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
    let per_cascade = max(bf_params.res * bf_params.res * bf_params.res, 1u);
    let cells = per_cascade * n_cascades(bf_params);
    let mean = bf_sum[0] / f32(cells);
    for (var w = gid.x; w < bf_params.n; w += stride) {
        var word = 0u;
        for (var b = 0u; b < 32u; b++) {
            let c = 32u * w + b;
            let limit = min(ldexp(bf_params.threshold, -i32(c / per_cascade)), mean);
            if (c < cells && bf_grid[c] > limit) {
                word |= 1u << b;
            }
        }
        bf_bits[w] = word;
    }
}

@group(0) @binding(0) var<storage, read_write> bp_bits: array<u32>;
@group(0) @binding(1) var<uniform> bp_params: GridParams;

// One word of cascade `level` per work item (res^3 is a multiple of 32:
// res a multiple of 4, checked by the host): reads only cascade level-1's
// words, writes only its own.
@compute @workgroup_size(WORKGROUP_SIZE)
fn bitfield_pool(@builtin(global_invocation_id) gid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let p = bp_params;
    let per_cascade = p.res * p.res * p.res;
    let fine = (p.level - 1u) * per_cascade;
    let lo = p.res / 4u;
    let hi = lo + p.res / 2u;
    for (var w = gid.x; w < p.n; w += stride) {
        var word = 0u;
        for (var b = 0u; b < 32u; b++) {
            let local = 32u * w + b;
            let c = vec3<u32>(local % p.res, (local / p.res) % p.res, local / (p.res * p.res));
            let inner = c.x >= lo && c.x < hi && c.y >= lo && c.y < hi && c.z >= lo && c.z < hi;
            if (inner) {
                // The 8 cells of cascade level-1 this cell covers.
                let f = 2u * (c - vec3<u32>(lo));
                var occupied_child = 0u;
                for (var j = 0u; j < 8u; j++) {
                    let q = f + vec3<u32>(j & 1u, (j >> 1u) & 1u, j >> 2u);
                    let child = fine + q.x + p.res * (q.y + p.res * q.z);
                    occupied_child |= (bp_bits[child >> 5u] >> (child & 31u)) & 1u;
                }
                word |= occupied_child << b;
            }
        }
        let out = p.level * (per_cascade / 32u) + w;
        bp_bits[out] |= word;
    }
}

@group(0) @binding(0) var<storage, read_write> bm_bits: array<u32>;
@group(0) @binding(1) var<uniform> bm_params: GridParams;

// One word of mip level m = bm_params.level per work item: reads only
// level m - 1's words, writes only its own (levels start on whole words).
@compute @workgroup_size(WORKGROUP_SIZE)
fn bitfield_mip(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let p = bm_params;
    let side = p.res >> p.level;
    let per_cascade = side * side * side;
    let cells = per_cascade * n_cascades(p);
    let fine_side = 2u * side;
    let fine_per_cascade = fine_side * fine_side * fine_side;
    let fine = mip_first_word(p.level - 1u, p.res, p.cascades);
    let out = mip_first_word(p.level, p.res, p.cascades);
    for (var w = gid.x; w < p.n; w += stride) {
        var word = 0u;
        for (var b = 0u; b < 32u; b++) {
            let local = 32u * w + b;
            if (local < cells) {
                let k = local / per_cascade;
                let i = local - k * per_cascade;
                let c = 2u * vec3<u32>(i % side, (i / side) % side, i / (side * side));
                var any = 0u;
                for (var j = 0u; j < 8u; j++) {
                    let q = c + vec3<u32>(j & 1u, (j >> 1u) & 1u, j >> 2u);
                    let child = k * fine_per_cascade + q.x + fine_side * (q.y + fine_side * q.z);
                    any |= (bm_bits[fine + (child >> 5u)] >> (child & 31u)) & 1u;
                }
                word |= any << b;
            }
        }
        bm_bits[out + w] = word;
    }
}
