// Multiresolution hash encoding (instant-ngp, Mueller et al. 2022), forward
// and backward. The math and the layouts, which crates/nerf/src/model/hash_grid.rs
// and the oracle crates/reference/src/hash_grid.rs follow exactly:
//
// Positions: 3 f32 per point, in the unit cube (the caller normalises by the
// scene's box). Each coordinate is clamped to [0, 1] first, so a point
// outside the cube is encoded as the nearest point on its surface. A NaN
// coordinate is kept (not clamped): its weights are NaN, so the point's
// encoding is NaN at every level (propagated, not hidden), and the backward
// adds NaN into the entries of the cell at coordinate 0 along that axis.
//
// Levels l = 0..L-1, described by the host in `levels` (LevelInfo):
//   scale_l = Nmin b^l - 1 (rounded to f32 on the host), b = exp(ln(Nmax/Nmin)/(L-1))
//   per axis: p = clamp(x, 0, 1) scale_l + 0.5, cell = floor(p), frac = p - cell
//   (tiny-cuda-nn's pos_fract); the point's cell has the 8 vertices
//   cell + {0,1}^3, vertex v weighted by prod_d (v_d ? frac_d : 1 - frac_d).
//   Vertices per axis: V_l = ceil(scale_l) + 2 (cell <= ceil(scale_l) for
//   x <= 1, plus its upper vertex), i.e. tiny-cuda-nn's grid resolution + 1.
//   Dense level (V_l^3 <= T): size_l = V_l^3, entry = x + V (y + V z).
//   Hashed level: size_l = T = 2^log2T, entry = (x ^ y*2654435761 ^ z*805459861) mod T
//   (u32 wrapping products; mod is `& (T - 1)`).
//   Levels are stored one after another: level l's entry e is table entry
//   offset_l + e, its feature f is table[(offset_l + e) F + f].
// Output, point-major: out[p (L F) + l F + f] = sum_v w_v table[(offset_l + entry(v)) F + f].
// The f32 forwards (and backward_level, its gradient table) access the table
// two floats at a time (`TablePair`, one 8-byte element: an entry's two
// features at F = 2, as tiny-cuda-nn loads an entry's features as one
// vector; forward_half reads its f16 pairs alike); at F = 1 a pair is two
// entries, so the host pads an odd-length table (to whole quads of floats).
//
// Backward: d table[(offset_l + entry(v)) F + f] += w_v dL/dout[p (L F) + l F + f]
// into a gradient table of the table's layout that the caller zeroed
// (accumulating: several backwards add up). dL/dposition is not computed.
//
// Work split (both directions): a workgroup handles a tile of WORKGROUP_SIZE
// consecutive points at one level (tiles ordered level-major, grid-stride over
// tiles), so a workgroup reads one level's part of the table, as
// tiny-cuda-nn does. `backward` first merges, in workgroup memory, the
// contributions of consecutive points of the tile that fall in the same
// cell (at coarse levels consecutive samples of a ray share a few cells):
// one invocation per run sums the members' w_v g_f and issues the 8 F
// atomics. `backward_atomic` issues every contribution as its own
// atomic. Both skip contributions that are exactly zero (adding +-0 to a
// zeroed or accumulated sum changes nothing).

override WORKGROUP_SIZE: u32 = 64u;
// Features per level: 1, 2, 4 or 8 (the host checks).
override N_FEATURES: u32 = 2u;
// Size of the private accumulators (N_FEATURES <= MAX_FEATURES).
const MAX_FEATURES: u32 = 8u;

const PRIME_Y: u32 = 2654435761u;
const PRIME_Z: u32 = 805459861u;

struct LevelInfo {
    // First entry of the level in the table.
    offset: u32,
    // Entries of the level: V^3 when dense, T (a power of two) when hashed.
    size: u32,
    // scale_l = Nmin b^l - 1.
    scale: f32,
    // V (vertices per axis) for a dense level, 0 for a hashed one.
    dense_side: u32,
}

// Table floats 2i and 2i + 1.
struct TablePair {
    first: f32,
    second: f32,
}

struct EncodeParams {
    n_points: u32,
    n_levels: u32,
}

// One axis of a point's cell.
struct Axis {
    cell: u32,
    frac: f32,
}

fn locate(x: f32, level: LevelInfo) -> Axis {
    let is_nan = !(x == x);
    let c = select(clamp(x, 0.0, 1.0), x, is_nan);
    let p = c * level.scale + 0.5;
    let fl = floor(p);
    var cell = u32(select(fl, 0.0, is_nan));
    if (level.dense_side != 0u) {
        // Never smaller for x in [0, 1] (cell <= ceil(scale) = V - 2); keeps
        // the index inside the level whatever the float unit does.
        cell = min(cell, level.dense_side - 2u);
    }
    return Axis(cell, p - fl);
}

fn entry_index(level: LevelInfo, x: u32, y: u32, z: u32) -> u32 {
    if (level.dense_side != 0u) {
        return x + level.dense_side * (y + level.dense_side * z);
    }
    return (x ^ (y * PRIME_Y) ^ (z * PRIME_Z)) & (level.size - 1u);
}

// Trilinear weight of corner c (bit 0: x, bit 1: y, bit 2: z), multiplied
// in axis order as tiny-cuda-nn does.
fn corner_weight(c: u32, ax: Axis, ay: Axis, az: Axis) -> f32 {
    let wx = select(1.0 - ax.frac, ax.frac, (c & 1u) != 0u);
    let wy = select(1.0 - ay.frac, ay.frac, (c & 2u) != 0u);
    let wz = select(1.0 - az.frac, az.frac, (c & 4u) != 0u);
    return wx * wy * wz;
}

// First table float of corner c's entry.
fn corner_base(c: u32, level: LevelInfo, ax: Axis, ay: Axis, az: Axis) -> u32 {
    let e = entry_index(level, ax.cell + (c & 1u), ay.cell + ((c >> 1u) & 1u), az.cell + (c >> 2u));
    return (level.offset + e) * N_FEATURES;
}

@group(0) @binding(0) var<storage, read> fw_positions: array<f32>;
@group(0) @binding(1) var<storage, read> fw_levels: array<LevelInfo>;
@group(0) @binding(2) var<storage, read> fw_table: array<TablePair>;
@group(0) @binding(3) var<storage, read_write> fw_out: array<f32>;
@group(0) @binding(4) var<uniform> fw_params: EncodeParams;

// Table float i from its pair (F = 1: entry i is half i % 2 of pair i / 2).
fn pair_half(pair: TablePair, i: u32) -> f32 {
    return select(pair.first, pair.second, (i & 1u) != 0u);
}

// Point p's encoding at level l (forward's work for one invocation).
fn encode_point_level(p: u32, l: u32, width: u32) {
    let level = fw_levels[l];
    let ax = locate(fw_positions[3u * p], level);
    let ay = locate(fw_positions[3u * p + 1u], level);
    let az = locate(fw_positions[3u * p + 2u], level);
    var acc: array<f32, MAX_FEATURES>;
    for (var f = 0u; f < N_FEATURES; f++) {
        acc[f] = 0.0;
    }
    for (var c = 0u; c < 8u; c++) {
        let w = corner_weight(c, ax, ay, az);
        let base = corner_base(c, level, ax, ay, az);
        if (N_FEATURES == 1u) {
            acc[0] += w * pair_half(fw_table[base >> 1u], base);
        } else {
            for (var f = 0u; f < N_FEATURES; f += 2u) {
                let pair = fw_table[(base + f) >> 1u];
                acc[f] += w * pair.first;
                acc[f + 1u] += w * pair.second;
            }
        }
    }
    let out = p * width + l * N_FEATURES;
    for (var f = 0u; f < N_FEATURES; f++) {
        fw_out[out + f] = acc[f];
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn forward(@builtin(local_invocation_index) lid: u32,
           @builtin(workgroup_id) wid: vec3<u32>,
           @builtin(num_workgroups) groups: vec3<u32>) {
    let n = fw_params.n_points;
    let tiles_per_level = (n + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let n_tiles = tiles_per_level * fw_params.n_levels;
    let width = fw_params.n_levels * N_FEATURES;
    for (var t = wid.x; t < n_tiles; t += groups.x) {
        let l = t / tiles_per_level;
        let p = (t - l * tiles_per_level) * WORKGROUP_SIZE + lid;
        if (p >= n) {
            continue;
        }
        encode_point_level(p, l, width);
    }
}

// The CPU shape of the forward (`forward_quads`): an invocation encodes four
// consecutive points p0..p0+3 at one level, lane i of every vec4 being point
// p0 + i. A CPU driver that runs a workgroup's invocations one after another
// in a loop then still computes four points per instruction: PoCL does not
// vectorise `forward` across work-items (its SLP pass pairs the two
// features first; docs/design.md, "What PoCL's work-item vectoriser
// refuses"), and here the source says what to put side by side. Per lane
// the arithmetic is forward's, operation for operation. A workgroup covers
// 4 WORKGROUP_SIZE points at one level (tiles level-major, grid-stride over
// tiles); lanes past the last point read point n - 1 and store nothing.

// The four points' cells and fractions along one axis.
struct Axis4 {
    cell: vec4<u32>,
    frac: vec4<f32>,
}

// `locate` for four coordinates. Without a NaN it is `locate`'s arithmetic
// on each lane (clamp, then p = c scale + 0.5, cell = floor(p), the dense
// clamp); a NaN lane -- rare -- sends all four through `locate` itself, so
// NaN keeps its meaning without vectors of bool.
fn locate4(x: vec4<f32>, level: LevelInfo) -> Axis4 {
    if (x.x == x.x && x.y == x.y && x.z == x.z && x.w == x.w) {
        let p = clamp(x, vec4<f32>(0.0), vec4<f32>(1.0)) * level.scale + 0.5;
        let fl = floor(p);
        var cell = vec4<u32>(fl);
        if (level.dense_side != 0u) {
            cell = min(cell, vec4<u32>(level.dense_side - 2u));
        }
        return Axis4(cell, p - fl);
    }
    let a = locate(x.x, level);
    let b = locate(x.y, level);
    let c = locate(x.z, level);
    let d = locate(x.w, level);
    return Axis4(vec4<u32>(a.cell, b.cell, c.cell, d.cell), vec4<f32>(a.frac, b.frac, c.frac, d.frac));
}

// `corner_weight` for four points (the same products in the same order).
fn corner_weight4(c: u32, ax: Axis4, ay: Axis4, az: Axis4) -> vec4<f32> {
    let wx = select(1.0 - ax.frac, ax.frac, (c & 1u) != 0u);
    let wy = select(1.0 - ay.frac, ay.frac, (c & 2u) != 0u);
    let wz = select(1.0 - az.frac, az.frac, (c & 4u) != 0u);
    return wx * wy * wz;
}

// `corner_base` for four points: `entry_index` on vec4<u32> lanes.
fn corner_base4(c: u32, level: LevelInfo, ax: Axis4, ay: Axis4, az: Axis4) -> vec4<u32> {
    let x = ax.cell + (c & 1u);
    let y = ay.cell + ((c >> 1u) & 1u);
    let z = az.cell + (c >> 2u);
    var e: vec4<u32>;
    if (level.dense_side != 0u) {
        e = x + level.dense_side * (y + level.dense_side * z);
    } else {
        e = (x ^ (y * PRIME_Y) ^ (z * PRIME_Z)) & vec4<u32>(level.size - 1u);
    }
    return (level.offset + e) * N_FEATURES;
}

// Points p0..p0+3's encodings at level l, lane i of every vec4 being point
// p0 + i (forward_quads' work for one invocation). Lanes past the last
// point repeat it (their results are dropped).
fn encode_quad_level(p0: u32, n: u32, l: u32, width: u32) {
    let level = fw_levels[l];
    let q = 3u * min(vec4<u32>(p0) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(n - 1u));
    let ax = locate4(vec4<f32>(fw_positions[q.x], fw_positions[q.y], fw_positions[q.z], fw_positions[q.w]), level);
    let ay = locate4(vec4<f32>(fw_positions[q.x + 1u], fw_positions[q.y + 1u], fw_positions[q.z + 1u], fw_positions[q.w + 1u]), level);
    let az = locate4(vec4<f32>(fw_positions[q.x + 2u], fw_positions[q.y + 2u], fw_positions[q.z + 2u], fw_positions[q.w + 2u]), level);
    var acc: array<vec4<f32>, MAX_FEATURES>;
    for (var f = 0u; f < N_FEATURES; f++) {
        acc[f] = vec4<f32>(0.0);
    }
    for (var c = 0u; c < 8u; c++) {
        let w = corner_weight4(c, ax, ay, az);
        let b = corner_base4(c, level, ax, ay, az);
        if (N_FEATURES == 1u) {
            let t = vec4<f32>(pair_half(fw_table[b.x >> 1u], b.x), pair_half(fw_table[b.y >> 1u], b.y),
                              pair_half(fw_table[b.z >> 1u], b.z), pair_half(fw_table[b.w >> 1u], b.w));
            acc[0] += w * t;
        } else {
            // One 8-byte element per point and pair: on PoCL four plain
            // loads instead of two gathers of four floats (docs/design.md,
            // "The table read in pairs of floats").
            for (var f = 0u; f < N_FEATURES; f += 2u) {
                let h = (b + f) >> vec4<u32>(1u);
                let t0 = fw_table[h.x];
                let t1 = fw_table[h.y];
                let t2 = fw_table[h.z];
                let t3 = fw_table[h.w];
                acc[f] += w * vec4<f32>(t0.first, t1.first, t2.first, t3.first);
                acc[f + 1u] += w * vec4<f32>(t0.second, t1.second, t2.second, t3.second);
            }
        }
    }
    let out = p0 * width + l * N_FEATURES;
    for (var f = 0u; f < N_FEATURES; f++) {
        fw_out[out + f] = acc[f].x;
        if (p0 + 1u < n) {
            fw_out[out + width + f] = acc[f].y;
        }
        if (p0 + 2u < n) {
            fw_out[out + 2u * width + f] = acc[f].z;
        }
        if (p0 + 3u < n) {
            fw_out[out + 3u * width + f] = acc[f].w;
        }
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn forward_quads(@builtin(local_invocation_index) lid: u32,
                 @builtin(workgroup_id) wid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let n = fw_params.n_points;
    let per_tile = 4u * WORKGROUP_SIZE;
    let tiles_per_level = (n + per_tile - 1u) / per_tile;
    let n_tiles = tiles_per_level * fw_params.n_levels;
    let width = fw_params.n_levels * N_FEATURES;
    for (var t = wid.x; t < n_tiles; t += groups.x) {
        let l = t / tiles_per_level;
        let p0 = (t - l * tiles_per_level) * per_tile + 4u * lid;
        if (p0 >= n) {
            continue;
        }
        encode_quad_level(p0, n, l, width);
    }
}

// Reusing an earlier pass's encodings (`forward_reuse`, `forward_quads_reuse`;
// the occlusion pass, crates/nerf/src/field/mod.rs): the second march of a
// truncated ray emits a prefix of the first march's samples at the same
// positions, bit for bit (truncate_rays only pulls the ray's far end in),
// and the density-only pass has already encoded them. fr_sources[p] is
// point p's row in fr_previous (the earlier encodings, the same table),
// or NO_SOURCE for a point the earlier pass did not encode (a ray that
// did not stop within the first march's cap keeps samples past it). A
// point with a source copies that row's level; the rest are encoded as
// `forward` (points) or `forward_quads` (quads) encode them. A quad with
// a point without a source encodes all four and then copies over the rows
// of those with one (a ray's points without a source are the tail of its
// range, so quads seldom mix): in either shape a point with a source gets
// its source row exactly. A quad whose four points all have a source (the
// common case) is copied row by row, every level at once, by its level-0
// tile: one contiguous row a point, not a pair of floats at each level's.
const NO_SOURCE: u32 = 0xffffffffu;

@group(0) @binding(5) var<storage, read> fr_sources: array<u32>;
@group(0) @binding(6) var<storage, read> fr_previous: array<f32>;

// Point p's level l, copied from its source row.
fn copy_level(p: u32, src: u32, l: u32, width: u32) {
    for (var f = 0u; f < N_FEATURES; f++) {
        fw_out[p * width + l * N_FEATURES + f] = fr_previous[src * width + l * N_FEATURES + f];
    }
}

// Point p's whole row (every level), copied from its source row.
fn copy_row(p: u32, src: u32, width: u32) {
    for (var c = 0u; c < width; c++) {
        fw_out[p * width + c] = fr_previous[src * width + c];
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn forward_reuse(@builtin(local_invocation_index) lid: u32,
                 @builtin(workgroup_id) wid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let n = fw_params.n_points;
    let tiles_per_level = (n + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let n_tiles = tiles_per_level * fw_params.n_levels;
    let width = fw_params.n_levels * N_FEATURES;
    for (var t = wid.x; t < n_tiles; t += groups.x) {
        let l = t / tiles_per_level;
        let p = (t - l * tiles_per_level) * WORKGROUP_SIZE + lid;
        if (p >= n) {
            continue;
        }
        let src = fr_sources[p];
        if (src != NO_SOURCE) {
            copy_level(p, src, l, width);
            continue;
        }
        encode_point_level(p, l, width);
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn forward_quads_reuse(@builtin(local_invocation_index) lid: u32,
                       @builtin(workgroup_id) wid: vec3<u32>,
                       @builtin(num_workgroups) groups: vec3<u32>) {
    let n = fw_params.n_points;
    let per_tile = 4u * WORKGROUP_SIZE;
    let tiles_per_level = (n + per_tile - 1u) / per_tile;
    let n_tiles = tiles_per_level * fw_params.n_levels;
    let width = fw_params.n_levels * N_FEATURES;
    for (var t = wid.x; t < n_tiles; t += groups.x) {
        let l = t / tiles_per_level;
        let p0 = (t - l * tiles_per_level) * per_tile + 4u * lid;
        if (p0 >= n) {
            continue;
        }
        // Lanes past the last point repeat it (their results are dropped).
        let pts = min(vec4<u32>(p0) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(n - 1u));
        let src = vec4<u32>(fr_sources[pts.x], fr_sources[pts.y], fr_sources[pts.z], fr_sources[pts.w]);
        // NO_SOURCE is the largest u32: all four have a source iff their max is not it.
        if (max(max(src.x, src.y), max(src.z, src.w)) != NO_SOURCE) {
            // A quad copied whole (the common case) is copied row by row,
            // every level at once, by its level-0 tile: one contiguous row
            // per point instead of a pair of floats at each level's tile.
            if (l == 0u) {
                for (var i = 0u; i < 4u; i++) {
                    if (p0 + i < n) {
                        copy_row(p0 + i, src[i], width);
                    }
                }
            }
            continue;
        }
        encode_quad_level(p0, n, l, width);
        for (var i = 0u; i < 4u; i++) {
            if (p0 + i < n && src[i] != NO_SOURCE) {
                copy_level(p0 + i, src[i], l, width);
            }
        }
    }
}

// The same encoding from the table stored in half precision (the
// `table_precision: f16` setting; tiny-cuda-nn's f16 parameters with f32
// arithmetic): table float i is half i % 2 of fh_table[i / 2], as
// common/half lays it out (primitives.wgsl's pack_half on upload, adam.wgsl's
// update_half after each step), widened to f32 exactly, and the
// interpolation is forward's. The error this adds to forward's is the
// storage's: each |h(t) - t| < 2^-10 |t| (2^-24 below f16's normal
// range), weighted by w_v. N_FEATURES is 1 or even, so for F >= 2 an
// entry's features start on a whole u32.
@group(0) @binding(0) var<storage, read> fh_positions: array<f32>;
@group(0) @binding(1) var<storage, read> fh_levels: array<LevelInfo>;
@group(0) @binding(2) var<storage, read> fh_table: array<u32>;
@group(0) @binding(3) var<storage, read_write> fh_out: array<f32>;
@group(0) @binding(4) var<uniform> fh_params: EncodeParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn forward_half(@builtin(local_invocation_index) lid: u32,
                @builtin(workgroup_id) wid: vec3<u32>,
                @builtin(num_workgroups) groups: vec3<u32>) {
    let n = fh_params.n_points;
    let tiles_per_level = (n + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let n_tiles = tiles_per_level * fh_params.n_levels;
    let width = fh_params.n_levels * N_FEATURES;
    var acc: array<f32, MAX_FEATURES>;
    for (var t = wid.x; t < n_tiles; t += groups.x) {
        let l = t / tiles_per_level;
        let p = (t - l * tiles_per_level) * WORKGROUP_SIZE + lid;
        if (p >= n) {
            continue;
        }
        let level = fh_levels[l];
        let ax = locate(fh_positions[3u * p], level);
        let ay = locate(fh_positions[3u * p + 1u], level);
        let az = locate(fh_positions[3u * p + 2u], level);
        for (var f = 0u; f < N_FEATURES; f++) {
            acc[f] = 0.0;
        }
        for (var c = 0u; c < 8u; c++) {
            let w = corner_weight(c, ax, ay, az);
            let base = corner_base(c, level, ax, ay, az);
            if (N_FEATURES == 1u) {
                let pair = unpack2x16float(fh_table[base >> 1u]);
                acc[0] += w * select(pair.x, pair.y, (base & 1u) != 0u);
            } else {
                for (var f = 0u; f < N_FEATURES; f += 2u) {
                    let pair = unpack2x16float(fh_table[(base + f) >> 1u]);
                    acc[f] += w * pair.x;
                    acc[f + 1u] += w * pair.y;
                }
            }
        }
        let out = p * width + l * N_FEATURES;
        for (var f = 0u; f < N_FEATURES; f++) {
            fh_out[out + f] = acc[f];
        }
    }
}

@group(0) @binding(0) var<storage, read> bw_positions: array<f32>;
@group(0) @binding(1) var<storage, read> bw_levels: array<LevelInfo>;
@group(0) @binding(2) var<storage, read> bw_d_out: array<f32>;
@group(0) @binding(3) var<storage, read_write> bw_grad: array<atomic<f32>>;
@group(0) @binding(4) var<uniform> bw_params: EncodeParams;

// Every contribution is its own atomic add.
@compute @workgroup_size(WORKGROUP_SIZE)
fn backward_atomic(@builtin(local_invocation_index) lid: u32,
                   @builtin(workgroup_id) wid: vec3<u32>,
                   @builtin(num_workgroups) groups: vec3<u32>) {
    let n = bw_params.n_points;
    let tiles_per_level = (n + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let n_tiles = tiles_per_level * bw_params.n_levels;
    let width = bw_params.n_levels * N_FEATURES;
    for (var t = wid.x; t < n_tiles; t += groups.x) {
        let l = t / tiles_per_level;
        let p = (t - l * tiles_per_level) * WORKGROUP_SIZE + lid;
        if (p >= n) {
            continue;
        }
        let level = bw_levels[l];
        let ax = locate(bw_positions[3u * p], level);
        let ay = locate(bw_positions[3u * p + 1u], level);
        let az = locate(bw_positions[3u * p + 2u], level);
        let g_base = p * width + l * N_FEATURES;
        for (var c = 0u; c < 8u; c++) {
            let w = corner_weight(c, ax, ay, az);
            let base = corner_base(c, level, ax, ay, az);
            for (var f = 0u; f < N_FEATURES; f++) {
                let v = w * bw_d_out[g_base + f];
                if (!(v == 0.0)) {
                    atomicAdd(&bw_grad[base + f], v);
                }
            }
        }
    }
}

// Per invocation of the tile: its cell (x, y, z, 1), or (0, 0, 0, 0) for an
// invocation past the last point; its 8 corner weights; its F gradients.
var<workgroup> wg_cell: array<vec4<u32>, WORKGROUP_SIZE>;
var<workgroup> wg_weight: array<f32, WORKGROUP_SIZE * 8u>;
var<workgroup> wg_d_out: array<f32, WORKGROUP_SIZE * N_FEATURES>;

// Both are valid cells (w = 1) and the same one.
fn same_cell(a: vec4<u32>, b: vec4<u32>) -> bool {
    return a.w == 1u && b.w == 1u && a.x == b.x && a.y == b.y && a.z == b.z;
}

// Contributions of consecutive points of the tile that share a cell (a run:
// samples along a ray, at a level coarse enough) are summed in workgroup
// memory first: the run's first invocation (its "leader") adds up
// sum_j w_{j,v} g_{j,f} over the run's members j in invocation order and
// issues one atomic per (vertex, feature). Points in the same cell but not
// consecutive are separate runs (finding them costs O(WORKGROUP_SIZE) per
// invocation; a run costs one comparison).
@compute @workgroup_size(WORKGROUP_SIZE)
fn backward(@builtin(local_invocation_index) lid: u32,
            @builtin(workgroup_id) wid: vec3<u32>,
            @builtin(num_workgroups) groups: vec3<u32>) {
    let n = bw_params.n_points;
    let tiles_per_level = (n + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let n_tiles = tiles_per_level * bw_params.n_levels;
    let width = bw_params.n_levels * N_FEATURES;
    var acc: array<f32, 64>; // 8 corners x MAX_FEATURES
    // The loop bounds depend only on the workgroup and the parameters, so
    // every invocation of a workgroup reaches the barriers together.
    for (var t = wid.x; t < n_tiles; t += groups.x) {
        let l = t / tiles_per_level;
        let p = (t - l * tiles_per_level) * WORKGROUP_SIZE + lid;
        let level = bw_levels[l];
        var key = vec4<u32>(0u, 0u, 0u, 0u);
        var ax = Axis(0u, 0.0);
        var ay = Axis(0u, 0.0);
        var az = Axis(0u, 0.0);
        if (p < n) {
            ax = locate(bw_positions[3u * p], level);
            ay = locate(bw_positions[3u * p + 1u], level);
            az = locate(bw_positions[3u * p + 2u], level);
            key = vec4<u32>(ax.cell, ay.cell, az.cell, 1u);
            for (var c = 0u; c < 8u; c++) {
                wg_weight[lid * 8u + c] = corner_weight(c, ax, ay, az);
            }
            let g_base = p * width + l * N_FEATURES;
            for (var f = 0u; f < N_FEATURES; f++) {
                wg_d_out[lid * N_FEATURES + f] = bw_d_out[g_base + f];
            }
        }
        wg_cell[lid] = key;
        workgroupBarrier();
        // A run's leader: the first invocation, or one whose predecessor is
        // in another cell (or past the last point).
        let previous = wg_cell[max(lid, 1u) - 1u];
        if (p < n && (lid == 0u || !same_cell(previous, key))) {
            for (var k = 0u; k < 8u * MAX_FEATURES; k++) {
                acc[k] = 0.0;
            }
            for (var j = lid; j < WORKGROUP_SIZE; j++) {
                if (!same_cell(wg_cell[j], key)) {
                    break;
                }
                for (var c = 0u; c < 8u; c++) {
                    let w = wg_weight[j * 8u + c];
                    for (var f = 0u; f < N_FEATURES; f++) {
                        acc[c * MAX_FEATURES + f] += w * wg_d_out[j * N_FEATURES + f];
                    }
                }
            }
            for (var c = 0u; c < 8u; c++) {
                let base = corner_base(c, level, ax, ay, az);
                for (var f = 0u; f < N_FEATURES; f++) {
                    let v = acc[c * MAX_FEATURES + f];
                    if (!(v == 0.0)) {
                        atomicAdd(&bw_grad[base + f], v);
                    }
                }
            }
        }
        // The next tile overwrites the workgroup arrays.
        workgroupBarrier();
    }
}

// sum + v, except that a contribution of exactly zero leaves the sum's bits
// as they are (-0 + +0 would be +0): the other backwards skip those.
fn add_nonzero(sum: f32, v: f32) -> f32 {
    return select(sum + v, sum, v == 0.0);
}

@group(0) @binding(0) var<storage, read> bl_positions: array<f32>;
@group(0) @binding(1) var<storage, read> bl_levels: array<LevelInfo>;
@group(0) @binding(2) var<storage, read> bl_d_out: array<f32>;
@group(0) @binding(3) var<storage, read_write> bl_grad: array<TablePair>;
@group(0) @binding(4) var<uniform> bl_params: EncodeParams;

// The CPU shape: one invocation per level (workgroups of one, grid-stride
// over the levels), walking every point in order and adding its
// contributions with plain read-modify-writes. No two invocations write
// the same float, because levels own disjoint ranges of the table (the
// host's layout), so no atomics are needed: on a CPU driver without float
// atomics (PoCL) each atomic is a compare-exchange loop that also stops
// the core from overlapping its cache misses. Each float's sum is then
// formed sequentially in point order. Only for devices with few cores (a
// GPU would run 16 invocations). The points go four at a time through
// forward_quads' vec4 helpers (cells, weights and entries), then their
// contributions are added point by point: the same sums in the same order.
// The gradient table is read and written two floats at a time (`TablePair`).
@compute @workgroup_size(1)
fn backward_level(@builtin(workgroup_id) wid: vec3<u32>,
                  @builtin(num_workgroups) groups: vec3<u32>) {
    let n = bl_params.n_points;
    let width = bl_params.n_levels * N_FEATURES;
    // Corner c's weights and first table floats for the quad's points.
    var weight: array<vec4<f32>, 8>;
    var base: array<vec4<u32>, 8>;
    for (var l = wid.x; l < bl_params.n_levels; l += groups.x) {
        let level = bl_levels[l];
        for (var p0 = 0u; p0 < n; p0 += 4u) {
            // Lanes past the last point repeat it and add nothing.
            let q = 3u * min(vec4<u32>(p0) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(n - 1u));
            let ax = locate4(vec4<f32>(bl_positions[q.x], bl_positions[q.y], bl_positions[q.z], bl_positions[q.w]), level);
            let ay = locate4(vec4<f32>(bl_positions[q.x + 1u], bl_positions[q.y + 1u], bl_positions[q.z + 1u], bl_positions[q.w + 1u]), level);
            let az = locate4(vec4<f32>(bl_positions[q.x + 2u], bl_positions[q.y + 2u], bl_positions[q.z + 2u], bl_positions[q.w + 2u]), level);
            for (var c = 0u; c < 8u; c++) {
                weight[c] = corner_weight4(c, ax, ay, az);
                base[c] = corner_base4(c, level, ax, ay, az);
            }
            for (var i = 0u; i < min(n - p0, 4u); i++) {
                let g_base = (p0 + i) * width + l * N_FEATURES;
                for (var c = 0u; c < 8u; c++) {
                    let b = base[c][i];
                    if (N_FEATURES == 1u) {
                        let v = weight[c][i] * bl_d_out[g_base];
                        if ((b & 1u) == 0u) {
                            bl_grad[b >> 1u].first = add_nonzero(bl_grad[b >> 1u].first, v);
                        } else {
                            bl_grad[b >> 1u].second = add_nonzero(bl_grad[b >> 1u].second, v);
                        }
                    } else {
                        // A pair of features, one 8-byte read-modify-write.
                        for (var f = 0u; f < N_FEATURES; f += 2u) {
                            let v0 = weight[c][i] * bl_d_out[g_base + f];
                            let v1 = weight[c][i] * bl_d_out[g_base + f + 1u];
                            let old = bl_grad[(b + f) >> 1u];
                            bl_grad[(b + f) >> 1u] = TablePair(add_nonzero(old.first, v0), add_nonzero(old.second, v1));
                        }
                    }
                }
            }
        }
    }
}
