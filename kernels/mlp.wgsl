// Fully fused MLP (tiny-cuda-nn's FullyFusedMLP; the seed's "thread-group
// matrix multiplication"), forward and backward, plus a naive
// one-sample-per-invocation baseline with exactly the same contract.
//
// Network (no biases, as tiny-cuda-nn): input width I = IN_DIM, H =
// HIDDEN_LAYERS >= 1 hidden layers of width W = WIDTH with ReLU, output width
// O = OUT_DIM with the output activation OUTPUT_ACTIVATION:
//   a_0 = x,  a_l = relu(W_{l-1} a_{l-1}) for l = 1..H,  z = W_H a_H,  y = act(z)
//   act: 0 none (y = z), 1 sigmoid (y = 1 / (1 + exp(-z))), 2 exp (y = exp(z),
//   "trunc_exp": the forward is the plain exp, overflowing to +inf above 88.7).
//
// Layouts (all f32, row-major per sample):
// - input  x[s * I + k], output y[s * O + j], dL/dy like y, dL/dx like x;
// - weights: layers consecutive, layer l a row-major [out_l x in_l] matrix
//   (y = W x): [W x I] at 0, then H - 1 of [W x W], then [O x W];
//   N_PARAMS = W I + (H - 1) W W + O W floats. Weight gradients alike.
//   The kernels read the weights as 32-bit words: the f32s' bits, or
//   (HALF_WEIGHTS = 1, the f16 storage) IEEE binary16 pairs in
//   common/half's layout, weight i being half i % 2 of word i / 2, widened
//   to f32 exactly; the arithmetic is f32 either way (tiny-cuda-nn keeps
//   its weights in f16 and accumulates in f32). Gradients stay f32.
// - training record, RECORD = H W + O columns per sample s: column
//   (l - 1) W + k holds a_l[k] (post-ReLU, l = 1..H), column H W + j holds
//   z[j] (the output's pre-activation). Stored in tiles of ROWS = 16
//   samples, each tile column-major: column c of sample s at
//   record_at(s, c) = (s / 16) 16 RECORD + 16 c + s % 16, so a tile's
//   feature is 16 consecutive floats (one struct load or store for the
//   wide kernels, where a row-major record took 16 scalar accesses to 16
//   cache lines). The buffer holds the batch rounded up to whole tiles;
//   rows past the batch may hold anything and are never read as data.
//
// Backward (from dL/dy and the stored record, nothing recomputed):
//   d_{H+1} = dL/dz = dL/dy * act'(z), with act' = 1 (none),
//     sigmoid(z) sigmoid(-z) (sigmoid; both factors rounding-accurate, no
//     cancellation in 1 - y, finite at any z), exp(clamp(z, -15, 15)) (exp:
//     the clamped "trunc_exp" gradient of nerfacc / redpill, so logits of
//     +-100 give finite gradients; the true derivative for |z| <= 15 only);
//   dL/dW_l += d_{l+1} a_l^T           (summed over the batch)
//   d_l = (W_l^T d_{l+1}) * [a_l > 0]   (l = H..1; relu'(z) = [a > 0])
//   dL/dx = W_0^T d_1                   (optional: params.want_d_input)
// Weight gradients are *added* (zero them before a batch); dL/dx is written.
//
// Tiled kernels: a workgroup of W invocations owns a tile of ROWS = 16
// samples. Activations of the tile live in workgroup memory across all
// layers, feature-major: tile[k][q] is a vec4 of rows 4q..4q+3 of
// feature k. For each layer an invocation owns output neuron j (j, j + W,
// ... when a layer is wider than W) and keeps the 16 outputs of that neuron
// in four vec4 registers, so every weight is read from global memory once
// per tile and used 16 times, against four vec4 loads from workgroup
// memory. The backward reduces each weight's gradient over the tile's rows
// (four vec4 products, summed across components) and adds it with one float
// atomic per weight per tile into "slice" (workgroup_id % n_slices) of the
// gradient buffer: n_slices = 1 adds straight into the gradients; n_slices
// = groups gives every workgroup its own (zeroed) slice, summed by
// `reduce_slices` in a second pass (the host launches more groups than
// slices only under a driver's loop limit; they then share slices).
//
// Device shape (DW_IN_WORKGROUP = 1, for CPU drivers): a float atomic is a
// compare-exchange loop there (OpenCL has no float atomics) and every
// workgroup runs on one core, so the backward instead accumulates each
// weight's gradient over all the tiles the workgroup strides through in
// workgroup memory (dw[p], N_PARAMS vec4s: the four row quads' partial sums,
// added across components once at the end; every weight is owned by one
// invocation, so no atomic and no barrier), and adds it with one atomic per
// weight per *workgroup* at the end, or stores it where the group's slice
// is its own (own_slice). Launched on a few workgroups, that is
// tiles / groups times fewer atomics; with a slice per group (as the host
// launches it, but under a driver's loop limit) the sums do not depend on
// the groups' timing, so a training step is the same bits every run. Same sums, other order: the depth of
// each weight's sum stays <= n_rows + ROWS + groups + 1.
//
// Blocked shape (forward_blocked, backward_blocked; for llvmpipe, where
// every load is a per-lane access dearer than an FMA): WIDTH / 4
// invocations, each owning four neurons, so a tile's quads are loaded once
// for four weights.
//
// Wide shape (forward_wide, backward_wide; for PoCL): the blocked shape's
// work on tiles of 16 scalar rows, which LLVM vectorises 8 or 16 wide (see
// forward_wide).
//
// Split shape (STORE_DELTAS = 1, with weight_grad; tiny-cuda-nn's layout of
// the work): the backward computes only d_l and dL/dx and writes every
// layer's deltas and inputs to two records; weight_grad forms the weight
// gradients from them in registers over row slices (see weight_grad).
//
// Grid: tiles (tiled) or samples (naive) are grid-strided over groups.x.

// Network shape (compile-time).
override IN_DIM: u32 = 32u;
override WIDTH: u32 = 64u;
override HIDDEN_LAYERS: u32 = 1u;
override OUT_DIM: u32 = 16u;
override OUTPUT_ACTIVATION: u32 = 0u;
override NAIVE_WORKGROUP_SIZE: u32 = 64u;
override REDUCE_WORKGROUP_SIZE: u32 = 256u;
// Invocations of the blocked shapes: four outputs each (see forward_blocked).
override BLOCKED_LANES: u32 = WIDTH / 4u;
// 1: the backward accumulates weight gradients in workgroup memory (above).
override DW_IN_WORKGROUP: u32 = 0u;
// 1: the backward computes no weight gradient and writes the records
// `weight_grad` reads instead (the split shape, below).
override STORE_DELTAS: u32 = 0u;
override WG_WORKGROUP_SIZE: u32 = 64u;
// 1: the weights are f16 pairs (see Layouts).
override HALF_WEIGHTS: u32 = 0u;

// Samples per tile: the register block of every invocation, four vec4s
// (the tiled kernels are written for exactly 4 quads).
const ROWS: u32 = 16u;
const QUADS: u32 = 4u;
// Widest layer the naive kernel holds in private memory.
const NAIVE_MAX_DIM: u32 = 128u;
// trunc_exp_grad: the exp output's clamped gradient.
// #import common/trunc_exp

override MAX_DIM: u32 = max(max(IN_DIM, WIDTH), OUT_DIM);
// A feature's 16 rows of a tile: QUADS vec4s. Tiles are arrays of these
// indexed [feature][quad], so the quad offset is a constant displacement
// and not a per-access index computation.
alias Quads = array<vec4<f32>, 4>;
override RECORD: u32 = HIDDEN_LAYERS * WIDTH + OUT_DIM;
// The split shape's row strides in vec4s (see bw_deltas).
override IN4: u32 = (IN_DIM + 3u) / 4u * 4u;
override ACT4: u32 = (IN4 + HIDDEN_LAYERS * WIDTH) / 4u;
override DELTA4: u32 = (HIDDEN_LAYERS * WIDTH + (OUT_DIM + 3u) / 4u * 4u) / 4u;
override N_PARAMS: u32 = WIDTH * IN_DIM + (HIDDEN_LAYERS - 1u) * WIDTH * WIDTH + OUT_DIM * WIDTH;
// 1: backward_wide's workgroup gradients hold one float per weight, four
// consecutive inputs' weights a vec4 (see backward_wide); needs every
// layer's input width a multiple of 4, so that each weight row is whole
// vec4s and an invocation's four inputs are always in the layer.
override WB_DW_BY_INPUT: u32 = select(0u, DW_IN_WORKGROUP, IN_DIM % 4u == 0u && WIDTH % 4u == 0u);
// 1: backward_wide forms the workgroup gradients in blocks of 16
// consecutive weights of a row (see wb_dw_blocks16), the same one float
// per weight; needs every layer's input width a multiple of 16, so that
// each weight row is whole blocks (every layer offset is then one too).
// Its row-major copy of each layer's input costs per input, its saving
// grows with the outputs: measured on PoCL (`cpu_time`, `mlp train wide`,
// I = 32, H = 2, O = 16, CPU ms medians of alternating runs against by
// input) W = 32 13.0 against 11.0, W = 64 24.5 / 26.5, W = 128 56.5 /
// 64.5; so from W = 64 on.
override WB_DW_BLOCKS16: u32 = select(0u, WB_DW_BY_INPUT, IN_DIM % 16u == 0u && WIDTH % 16u == 0u && WIDTH >= 64u);
// Blocks of 16 inputs of the widest layer.
override WB_BLOCKS: u32 = (MAX_DIM + 15u) / 16u;

struct MlpParams {
    n_rows: u32,
    // forward: write the training record.
    store_activations: u32,
    // backward: write dL/dx.
    want_d_input: u32,
    // backward: gradient slices (>= 1); reduce_slices: slices to sum.
    n_slices: u32,
}

fn layer_in(l: u32) -> u32 {
    return select(WIDTH, IN_DIM, l == 0u);
}

fn layer_out(l: u32) -> u32 {
    return select(WIDTH, OUT_DIM, l == HIDDEN_LAYERS);
}

fn layer_offset(l: u32) -> u32 {
    if (l == 0u) {
        return 0u;
    }
    return WIDTH * IN_DIM + (l - 1u) * WIDTH * WIDTH;
}

fn sigmoid(z: f32) -> f32 {
    // exp(-z) = +inf for z < -88.7 gives 0, exp(-z) -> 0 gives 1: never NaN.
    return 1.0 / (1.0 + exp(-z));
}

fn output_activation(z: f32) -> f32 {
    if (OUTPUT_ACTIVATION == 1u) {
        return sigmoid(z);
    }
    if (OUTPUT_ACTIVATION == 2u) {
        return exp(z);
    }
    return z;
}

// d act / dz as the backward uses it (see the header).
fn output_derivative(z: f32) -> f32 {
    if (OUTPUT_ACTIVATION == 1u) {
        return sigmoid(z) * sigmoid(-z);
    }
    if (OUTPUT_ACTIVATION == 2u) {
        return trunc_exp_grad(z);
    }
    return 1.0;
}

// ---------------------------------------------------------------- forward

@group(0) @binding(0) var<storage, read> fw_input: array<f32>;
@group(0) @binding(1) var<storage, read> fw_weights: array<u32>;
@group(0) @binding(2) var<storage, read_write> fw_output: array<f32>;
@group(0) @binding(3) var<storage, read_write> fw_record: array<f32>;
@group(0) @binding(4) var<uniform> fw_params: MlpParams;

// Weight i (see Layouts).
fn fw_w(i: u32) -> f32 {
    if (HALF_WEIGHTS != 0u) {
        return unpack2x16float(fw_weights[i / 2u])[i % 2u];
    }
    return bitcast<f32>(fw_weights[i]);
}

// Two tiles: a layer reads one and writes the other.
var<workgroup> fw_tile: array<Quads, 2u * MAX_DIM>;

// Where column `col` of sample s is in the record (see Layouts).
fn record_at(s: u32, col: u32) -> u32 {
    return (s / ROWS) * (ROWS * RECORD) + col * ROWS + s % ROWS;
}

// record_at(row0 + r, col) for a tile's first row row0 (a multiple of ROWS).
fn tile_record_at(row0: u32, r: u32, col: u32) -> u32 {
    return row0 * RECORD + col * ROWS + r;
}

// x[row0 + r][k], 0 past the batch.
fn fw_x(row0: u32, rows: u32, r: u32, k: u32) -> f32 {
    if (r < rows) {
        return fw_input[(row0 + r) * IN_DIM + k];
    }
    return 0.0;
}

// Store rows 4q..4q+3 (those in the batch) of record column `col`.
fn fw_store_record(row0: u32, rows: u32, q: u32, col: u32, v: vec4<f32>) {
    let r = 4u * q;
    let at = tile_record_at(row0, r, col);
    if (r < rows) { fw_record[at] = v.x; }
    if (r + 1u < rows) { fw_record[at + 1u] = v.y; }
    if (r + 2u < rows) { fw_record[at + 2u] = v.z; }
    if (r + 3u < rows) { fw_record[at + 3u] = v.w; }
}

// Store rows 4q..4q+3 of output j: y = act(z), and z in the record.
fn fw_store_output(row0: u32, rows: u32, q: u32, j: u32, z: vec4<f32>, store: bool) {
    let r = 4u * q;
    if (r < rows) { fw_output[(row0 + r) * OUT_DIM + j] = output_activation(z.x); }
    if (r + 1u < rows) { fw_output[(row0 + r + 1u) * OUT_DIM + j] = output_activation(z.y); }
    if (r + 2u < rows) { fw_output[(row0 + r + 2u) * OUT_DIM + j] = output_activation(z.z); }
    if (r + 3u < rows) { fw_output[(row0 + r + 3u) * OUT_DIM + j] = output_activation(z.w); }
    if (store) {
        fw_store_record(row0, rows, q, HIDDEN_LAYERS * WIDTH + j, z);
    }
}

// The input tile, by `lanes` invocations; rows past the batch are zero (and
// never stored).
fn fw_load_input_tile(row0: u32, rows: u32, lid: u32, lanes: u32) {
    for (var e = lid; e < IN_DIM * QUADS; e += lanes) {
        let k = e / QUADS;
        let r = 4u * (e % QUADS);
        fw_tile[k][e % QUADS] = vec4<f32>(fw_x(row0, rows, r, k), fw_x(row0, rows, r + 1u, k),
                                          fw_x(row0, rows, r + 2u, k), fw_x(row0, rows, r + 3u, k));
    }
}

// Output j of layer l for the tile's 16 rows (z, pre-activation): a hidden
// layer's ReLU into tile `dst` (and the record), or the network's output.
fn fw_finish(l: u32, row0: u32, rows: u32, dst: u32, j: u32, z0: vec4<f32>, z1: vec4<f32>, z2: vec4<f32>,
             z3: vec4<f32>, store: bool) {
    if (l < HIDDEN_LAYERS) {
        let t = dst + j;
        let a0 = max(z0, vec4<f32>(0.0));
        let a1 = max(z1, vec4<f32>(0.0));
        let a2 = max(z2, vec4<f32>(0.0));
        let a3 = max(z3, vec4<f32>(0.0));
        fw_tile[t][0] = a0;
        fw_tile[t][1] = a1;
        fw_tile[t][2] = a2;
        fw_tile[t][3] = a3;
        if (store) {
            let col = l * WIDTH + j;
            fw_store_record(row0, rows, 0u, col, a0);
            fw_store_record(row0, rows, 1u, col, a1);
            fw_store_record(row0, rows, 2u, col, a2);
            fw_store_record(row0, rows, 3u, col, a3);
        }
    } else {
        fw_store_output(row0, rows, 0u, j, z0, store);
        fw_store_output(row0, rows, 1u, j, z1, store);
        fw_store_output(row0, rows, 2u, j, z2, store);
        fw_store_output(row0, rows, 3u, j, z3, store);
    }
}

@compute @workgroup_size(WIDTH)
fn forward(@builtin(local_invocation_index) lid: u32,
           @builtin(workgroup_id) wid: vec3<u32>,
           @builtin(num_workgroups) groups: vec3<u32>) {
    let n = fw_params.n_rows;
    let store = fw_params.store_activations != 0u;
    let n_tiles = (n + ROWS - 1u) / ROWS;
    for (var tile = wid.x; tile < n_tiles; tile += groups.x) {
        let row0 = tile * ROWS;
        let rows = min(ROWS, n - row0);
        fw_load_input_tile(row0, rows, lid, WIDTH);
        workgroupBarrier();
        var src = 0u;
        for (var l = 0u; l <= HIDDEN_LAYERS; l++) {
            let dst = MAX_DIM - src;
            let n_in = layer_in(l);
            let n_out = layer_out(l);
            let w0 = layer_offset(l);
            for (var j = lid; j < n_out; j += WIDTH) {
                // z[r][j] = sum_k W[j][k] a[r][k] for the tile's 16 rows:
                // even k into z, odd k into y, added at the end (two
                // independent chains of multiply-adds: one chain waits on
                // the FMA latency, ~4 cycles, on CPUs).
                var z0 = vec4<f32>(0.0);
                var z1 = vec4<f32>(0.0);
                var z2 = vec4<f32>(0.0);
                var z3 = vec4<f32>(0.0);
                var y0 = vec4<f32>(0.0);
                var y1 = vec4<f32>(0.0);
                var y2 = vec4<f32>(0.0);
                var y3 = vec4<f32>(0.0);
                let wj = w0 + j * n_in;
                var k = 0u;
                for (; k + 1u < n_in; k += 2u) {
                    let w = fw_w(wj + k);
                    let v = fw_w(wj + k + 1u);
                    let t = src + k;
                    z0 += w * fw_tile[t][0];
                    z1 += w * fw_tile[t][1];
                    z2 += w * fw_tile[t][2];
                    z3 += w * fw_tile[t][3];
                    y0 += v * fw_tile[t + 1u][0];
                    y1 += v * fw_tile[t + 1u][1];
                    y2 += v * fw_tile[t + 1u][2];
                    y3 += v * fw_tile[t + 1u][3];
                }
                if (k < n_in) {
                    let w = fw_w(wj + k);
                    let t = src + k;
                    z0 += w * fw_tile[t][0];
                    z1 += w * fw_tile[t][1];
                    z2 += w * fw_tile[t][2];
                    z3 += w * fw_tile[t][3];
                }
                fw_finish(l, row0, rows, dst, j, z0 + y0, z1 + y1, z2 + y2, z3 + y3, store);
            }
            // The layer's output is complete, and its input no longer read.
            workgroupBarrier();
            src = dst;
        }
    }
}

// The blocked shape (for SIMD CPU drivers such as llvmpipe, where every
// load of a kernel is a per-lane access and dearer than an FMA): a quarter
// of the invocations, each owning four outputs j, j + L, j + 2L, j + 3L
// (L = BLOCKED_LANES), so each k loads 4 weights and the 16 rows' four
// vec4s once for 64 multiply-adds (against 17 loads for 16 in `forward`).
// The same products as `forward`, summed in one chain (forward uses two:
// even and odd k).

@compute @workgroup_size(BLOCKED_LANES)
fn forward_blocked(@builtin(local_invocation_index) lid: u32,
                   @builtin(workgroup_id) wid: vec3<u32>,
                   @builtin(num_workgroups) groups: vec3<u32>) {
    let n = fw_params.n_rows;
    let store = fw_params.store_activations != 0u;
    let n_tiles = (n + ROWS - 1u) / ROWS;
    let L = BLOCKED_LANES;
    for (var tile = wid.x; tile < n_tiles; tile += groups.x) {
        let row0 = tile * ROWS;
        let rows = min(ROWS, n - row0);
        fw_load_input_tile(row0, rows, lid, L);
        workgroupBarrier();
        var src = 0u;
        for (var l = 0u; l <= HIDDEN_LAYERS; l++) {
            let dst = MAX_DIM - src;
            let n_in = layer_in(l);
            let n_out = layer_out(l);
            let w0 = layer_offset(l);
            for (var ja = lid; ja < n_out; ja += 4u * L) {
                // Outputs past the layer read row n_out - 1 (in bounds) and
                // are never stored.
                let jb = ja + L;
                let jc = ja + 2u * L;
                let jd = ja + 3u * L;
                let wa = w0 + ja * n_in;
                let wb = w0 + min(jb, n_out - 1u) * n_in;
                let wc = w0 + min(jc, n_out - 1u) * n_in;
                let wd = w0 + min(jd, n_out - 1u) * n_in;
                var a0 = vec4<f32>(0.0); var a1 = vec4<f32>(0.0); var a2 = vec4<f32>(0.0); var a3 = vec4<f32>(0.0);
                var b0 = vec4<f32>(0.0); var b1 = vec4<f32>(0.0); var b2 = vec4<f32>(0.0); var b3 = vec4<f32>(0.0);
                var c0 = vec4<f32>(0.0); var c1 = vec4<f32>(0.0); var c2 = vec4<f32>(0.0); var c3 = vec4<f32>(0.0);
                var d0 = vec4<f32>(0.0); var d1 = vec4<f32>(0.0); var d2 = vec4<f32>(0.0); var d3 = vec4<f32>(0.0);
                for (var k = 0u; k < n_in; k++) {
                    let t = src + k;
                    let x0 = fw_tile[t][0];
                    let x1 = fw_tile[t][1];
                    let x2 = fw_tile[t][2];
                    let x3 = fw_tile[t][3];
                    let w_a = fw_w(wa + k);
                    let w_b = fw_w(wb + k);
                    let w_c = fw_w(wc + k);
                    let w_d = fw_w(wd + k);
                    a0 += w_a * x0; a1 += w_a * x1; a2 += w_a * x2; a3 += w_a * x3;
                    b0 += w_b * x0; b1 += w_b * x1; b2 += w_b * x2; b3 += w_b * x3;
                    c0 += w_c * x0; c1 += w_c * x1; c2 += w_c * x2; c3 += w_c * x3;
                    d0 += w_d * x0; d1 += w_d * x1; d2 += w_d * x2; d3 += w_d * x3;
                }
                fw_finish(l, row0, rows, dst, ja, a0, a1, a2, a3, store);
                if (jb < n_out) { fw_finish(l, row0, rows, dst, jb, b0, b1, b2, b3, store); }
                if (jc < n_out) { fw_finish(l, row0, rows, dst, jc, c0, c1, c2, c3, store); }
                if (jd < n_out) { fw_finish(l, row0, rows, dst, jd, d0, d1, d2, d3, store); }
            }
            workgroupBarrier();
            src = dst;
        }
    }
}

// The wide shape (forward_wide; for PoCL): `forward_blocked`'s work (WIDTH
// / 4 invocations, four outputs each, every tile row of an input loaded
// once for four weights) on tiles whose 16 rows are scalars, not four
// vec4s. PoCL does not vectorise these kernels across work-items (see the
// header), so what runs is each invocation's own code. The OpenCL writer
// makes a Rows16 one `float16` and mad16 one 16-wide multiply-add (its
// lane structs), so the inner loop is, per input k, one 16-wide load of
// the tile row and four multiply-adds with broadcast weights, 512-bit on
// an AVX-512 CPU. Left to LLVM's SLP vectoriser (LLVM 15), the 16 scalar
// operations became two 8-wide ones (the CPU tuning's preferred width),
// and vec4 operations are never merged into wider ones. A whole
// feature is one struct (not an array indexed by the row) so that every
// access has a constant offset: naga's OpenCL indices are u32 sums that
// may wrap, across which LLVM merges no loads.
struct Rows16 {
    r0: f32, r1: f32, r2: f32, r3: f32,
    r4: f32, r5: f32, r6: f32, r7: f32,
    r8: f32, r9: f32, r10: f32, r11: f32,
    r12: f32, r13: f32, r14: f32, r15: f32,
}

// acc + w x, row by row.
fn mad16(acc: Rows16, w: f32, x: Rows16) -> Rows16 {
    return Rows16(acc.r0 + w * x.r0, acc.r1 + w * x.r1,
        acc.r2 + w * x.r2, acc.r3 + w * x.r3,
        acc.r4 + w * x.r4, acc.r5 + w * x.r5,
        acc.r6 + w * x.r6, acc.r7 + w * x.r7,
        acc.r8 + w * x.r8, acc.r9 + w * x.r9,
        acc.r10 + w * x.r10, acc.r11 + w * x.r11,
        acc.r12 + w * x.r12, acc.r13 + w * x.r13,
        acc.r14 + w * x.r14, acc.r15 + w * x.r15);
}

fn relu16(z: Rows16) -> Rows16 {
    return Rows16(max(z.r0, 0.0), max(z.r1, 0.0), max(z.r2, 0.0), max(z.r3, 0.0),
        max(z.r4, 0.0), max(z.r5, 0.0), max(z.r6, 0.0), max(z.r7, 0.0),
        max(z.r8, 0.0), max(z.r9, 0.0), max(z.r10, 0.0), max(z.r11, 0.0),
        max(z.r12, 0.0), max(z.r13, 0.0), max(z.r14, 0.0), max(z.r15, 0.0));
}

// Two tiles: a layer reads one and writes the other.
var<workgroup> wd_tile: array<Rows16, 2u * MAX_DIM>;

// Feature k of the tile's rows, 0 past the batch.
fn wd_input(row0: u32, rows: u32, k: u32) -> Rows16 {
    return Rows16(fw_x(row0, rows, 0u, k), fw_x(row0, rows, 1u, k),
        fw_x(row0, rows, 2u, k), fw_x(row0, rows, 3u, k),
        fw_x(row0, rows, 4u, k), fw_x(row0, rows, 5u, k),
        fw_x(row0, rows, 6u, k), fw_x(row0, rows, 7u, k),
        fw_x(row0, rows, 8u, k), fw_x(row0, rows, 9u, k),
        fw_x(row0, rows, 10u, k), fw_x(row0, rows, 11u, k),
        fw_x(row0, rows, 12u, k), fw_x(row0, rows, 13u, k),
        fw_x(row0, rows, 14u, k), fw_x(row0, rows, 15u, k));
}

// forward_wide's view of the record (fw_record's binding): a tile's
// column is one Rows16, all 16 rows stored (those past the batch hold the
// forward of zero inputs; the buffer is whole tiles).
@group(0) @binding(3) var<storage, read_write> fw_record_rows: array<Rows16>;

fn wd_output(row0: u32, rows: u32, r: u32, j: u32, z: f32) {
    if (r < rows) {
        fw_output[(row0 + r) * OUT_DIM + j] = output_activation(z);
    }
}

// Output j of layer l for the tile's rows (z, pre-activation): a hidden
// layer's ReLU into tile `dst` (and the record), or the network's output.
fn wd_finish(l: u32, row0: u32, rows: u32, dst: u32, j: u32, z: Rows16, store: bool) {
    if (l < HIDDEN_LAYERS) {
        let a = relu16(z);
        wd_tile[dst + j] = a;
        if (store) {
            fw_record_rows[row0 / ROWS * RECORD + l * WIDTH + j] = a;
        }
    } else {
        if (store) {
            fw_record_rows[row0 / ROWS * RECORD + HIDDEN_LAYERS * WIDTH + j] = z;
        }
        wd_output(row0, rows, 0u, j, z.r0);
        wd_output(row0, rows, 1u, j, z.r1);
        wd_output(row0, rows, 2u, j, z.r2);
        wd_output(row0, rows, 3u, j, z.r3);
        wd_output(row0, rows, 4u, j, z.r4);
        wd_output(row0, rows, 5u, j, z.r5);
        wd_output(row0, rows, 6u, j, z.r6);
        wd_output(row0, rows, 7u, j, z.r7);
        wd_output(row0, rows, 8u, j, z.r8);
        wd_output(row0, rows, 9u, j, z.r9);
        wd_output(row0, rows, 10u, j, z.r10);
        wd_output(row0, rows, 11u, j, z.r11);
        wd_output(row0, rows, 12u, j, z.r12);
        wd_output(row0, rows, 13u, j, z.r13);
        wd_output(row0, rows, 14u, j, z.r14);
        wd_output(row0, rows, 15u, j, z.r15);
    }
}

@compute @workgroup_size(BLOCKED_LANES)
fn forward_wide(@builtin(local_invocation_index) lid: u32,
                @builtin(workgroup_id) wid: vec3<u32>,
                @builtin(num_workgroups) groups: vec3<u32>) {
    let n = fw_params.n_rows;
    let store = fw_params.store_activations != 0u;
    let n_tiles = (n + ROWS - 1u) / ROWS;
    let L = BLOCKED_LANES;
    for (var tile = wid.x; tile < n_tiles; tile += groups.x) {
        let row0 = tile * ROWS;
        let rows = min(ROWS, n - row0);
        for (var k = lid; k < IN_DIM; k += L) {
            wd_tile[k] = wd_input(row0, rows, k);
        }
        workgroupBarrier();
        var src = 0u;
        for (var l = 0u; l <= HIDDEN_LAYERS; l++) {
            let dst = MAX_DIM - src;
            let n_in = layer_in(l);
            let n_out = layer_out(l);
            let w0 = layer_offset(l);
            // Outputs j..j+3: consecutive, so a layer narrower than the
            // group leaves whole invocations idle (free on a CPU driver)
            // instead of computing outputs past the layer. Those past it
            // read row n_out - 1 (in bounds) and are never stored.
            for (var j = 4u * lid; j < n_out; j += 4u * L) {
                let wa = w0 + j * n_in;
                let wb = w0 + min(j + 1u, n_out - 1u) * n_in;
                let wc = w0 + min(j + 2u, n_out - 1u) * n_in;
                let wd = w0 + min(j + 3u, n_out - 1u) * n_in;
                // z[r][j'] = sum_k W[j'][k] a[r][k] for j' = j..j+3, the
                // tile's 16 rows at once.
                var a = Rows16();
                var b = Rows16();
                var c = Rows16();
                var d = Rows16();
                for (var k = 0u; k < n_in; k++) {
                    let x = wd_tile[src + k];
                    a = mad16(a, fw_w(wa + k), x);
                    b = mad16(b, fw_w(wb + k), x);
                    c = mad16(c, fw_w(wc + k), x);
                    d = mad16(d, fw_w(wd + k), x);
                }
                wd_finish(l, row0, rows, dst, j, a, store);
                if (j + 1u < n_out) { wd_finish(l, row0, rows, dst, j + 1u, b, store); }
                if (j + 2u < n_out) { wd_finish(l, row0, rows, dst, j + 2u, c, store); }
                if (j + 3u < n_out) { wd_finish(l, row0, rows, dst, j + 3u, d, store); }
            }
            workgroupBarrier();
            src = dst;
        }
    }
}

// The baseline: one invocation per sample, weights and inputs read from
// global memory by every invocation, the activation vector in private memory.
@compute @workgroup_size(NAIVE_WORKGROUP_SIZE)
fn forward_naive(@builtin(global_invocation_id) gid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let n = fw_params.n_rows;
    let store = fw_params.store_activations != 0u;
    let stride = groups.x * NAIVE_WORKGROUP_SIZE;
    // Outside the loop, as in `forward`.
    var h: array<f32, NAIVE_MAX_DIM>;
    var next: array<f32, NAIVE_MAX_DIM>;
    for (var s = gid.x; s < n; s += stride) {
        for (var k = 0u; k < IN_DIM; k++) {
            h[k] = fw_input[s * IN_DIM + k];
        }
        for (var l = 0u; l <= HIDDEN_LAYERS; l++) {
            let n_in = layer_in(l);
            let n_out = layer_out(l);
            let w0 = layer_offset(l);
            for (var j = 0u; j < n_out; j++) {
                var acc = 0.0;
                for (var k = 0u; k < n_in; k++) {
                    acc += fw_w(w0 + j * n_in + k) * h[k];
                }
                if (l < HIDDEN_LAYERS) {
                    let a = max(acc, 0.0);
                    next[j] = a;
                    if (store) {
                        fw_record[record_at(s, l * WIDTH + j)] = a;
                    }
                } else {
                    fw_output[s * OUT_DIM + j] = output_activation(acc);
                    if (store) {
                        fw_record[record_at(s, HIDDEN_LAYERS * WIDTH + j)] = acc;
                    }
                }
            }
            for (var j = 0u; j < n_out; j++) {
                h[j] = next[j];
            }
        }
    }
}

// --------------------------------------------------------------- backward

@group(0) @binding(0) var<storage, read> bw_input: array<f32>;
@group(0) @binding(1) var<storage, read> bw_weights: array<u32>;
@group(0) @binding(2) var<storage, read> bw_record: array<f32>;
@group(0) @binding(3) var<storage, read> bw_d_output: array<f32>;
@group(0) @binding(4) var<storage, read_write> bw_d_weights: array<atomic<f32>>;
@group(0) @binding(5) var<storage, read_write> bw_d_input: array<f32>;
@group(0) @binding(6) var<uniform> bw_params: MlpParams;
// STORE_DELTAS: the split shape's records, row-major in vec4s of four
// columns (rows past the batch up to its last tile are 0): bw_acts holds
// per row x (IN_DIM columns, padded to IN4) then a_1..a_H (WIDTH each),
// ACT4 vec4s; bw_deltas holds d_1..d_{H+1} (layer l's output gradients at
// column l WIDTH), the last padded to a multiple of 4, DELTA4 vec4s.
// Padding columns hold a copy of the last real column and are never used.
// Not bound by backward_naive.
@group(0) @binding(7) var<storage, read_write> bw_deltas: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> bw_acts: array<vec4<f32>>;

// Two tiles of d (a layer reads d_{l+1} and writes d_l), one of a_l; the
// forward's feature-major vec4 layout.
var<workgroup> bw_delta: array<Quads, 2u * MAX_DIM>;
var<workgroup> bw_act: array<Quads, MAX_DIM>;
// The workgroup's weight gradients (DW_IN_WORKGROUP = 1; one float otherwise).
var<workgroup> bw_dw: array<vec4<f32>, max(1u, DW_IN_WORKGROUP * N_PARAMS)>;

// Weight i (see Layouts).
fn bw_w(i: u32) -> f32 {
    if (HALF_WEIGHTS != 0u) {
        return unpack2x16float(bw_weights[i / 2u])[i % 2u];
    }
    return bitcast<f32>(bw_weights[i]);
}

// d_{H+1}[r][j] = dL/dy * act'(z), 0 past the batch.
fn bw_output_grad(row0: u32, rows: u32, r: u32, j: u32) -> f32 {
    if (r < rows) {
        let z = bw_record[tile_record_at(row0, r, HIDDEN_LAYERS * WIDTH + j)];
        return bw_d_output[(row0 + r) * OUT_DIM + j] * output_derivative(z);
    }
    return 0.0;
}

// a_l[r][k]: the input (l = 0) or the stored hidden activation, 0 past the batch.
fn bw_layer_input(l: u32, row0: u32, rows: u32, r: u32, k: u32) -> f32 {
    if (r < rows) {
        if (l == 0u) {
            return bw_input[(row0 + r) * IN_DIM + k];
        }
        return bw_record[tile_record_at(row0, r, (l - 1u) * WIDTH + k)];
    }
    return 0.0;
}

// g where a > 0, else 0 (relu'(z) = [a > 0]), per component.
fn relu_mask(g: vec4<f32>, a: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(select(0.0, g.x, a.x > 0.0), select(0.0, g.y, a.y > 0.0),
                     select(0.0, g.z, a.z > 0.0), select(0.0, g.w, a.w > 0.0));
}

// dL/dx for rows 4q..4q+3 (those in the batch) of input k.
fn bw_store_d_input(row0: u32, rows: u32, q: u32, k: u32, v: vec4<f32>) {
    let r = 4u * q;
    if (r < rows) { bw_d_input[(row0 + r) * IN_DIM + k] = v.x; }
    if (r + 1u < rows) { bw_d_input[(row0 + r + 1u) * IN_DIM + k] = v.y; }
    if (r + 2u < rows) { bw_d_input[(row0 + r + 2u) * IN_DIM + k] = v.z; }
    if (r + 3u < rows) { bw_d_input[(row0 + r + 3u) * IN_DIM + k] = v.w; }
}

// The tile of d_{H+1} = dL/dz, by `lanes` invocations.
fn bw_load_output_grad_tile(row0: u32, rows: u32, lid: u32, lanes: u32) {
    for (var e = lid; e < OUT_DIM * QUADS; e += lanes) {
        let j = e / QUADS;
        let r = 4u * (e % QUADS);
        bw_delta[j][e % QUADS] = vec4<f32>(bw_output_grad(row0, rows, r, j), bw_output_grad(row0, rows, r + 1u, j),
                                           bw_output_grad(row0, rows, r + 2u, j), bw_output_grad(row0, rows, r + 3u, j));
    }
}

// The tile of layer l's input a_l, by `lanes` invocations.
fn bw_load_act_tile(l: u32, row0: u32, rows: u32, n_in: u32, lid: u32, lanes: u32) {
    for (var e = lid; e < n_in * QUADS; e += lanes) {
        let k = e / QUADS;
        let r = 4u * (e % QUADS);
        bw_act[k][e % QUADS] = vec4<f32>(bw_layer_input(l, row0, rows, r, k), bw_layer_input(l, row0, rows, r + 1u, k),
                                         bw_layer_input(l, row0, rows, r + 2u, k), bw_layer_input(l, row0, rows, r + 3u, k));
    }
}

// Weight e's share of a tile, q (the 16 rows' products, four per
// component): into this invocation's own entry of dw (summed across
// components once, at the end), or one atomic per weight per tile.
fn bw_add_weight_grad(slice: u32, e: u32, q: vec4<f32>) {
    if (DW_IN_WORKGROUP != 0u) {
        bw_dw[e] += q;
    } else {
        let g = (q.x + q.y) + (q.z + q.w);
        if (g != 0.0) {
            atomicAdd(&bw_d_weights[slice + e], g);
        }
    }
}

// d_l[r][k] for the tile's rows from p = sum_j W[j][k] d[r][j]: masked by
// relu' into tile `nxt`, or (l = 0) stored as dL/dx.
fn bw_finish_delta(l: u32, row0: u32, rows: u32, nxt: u32, k: u32, p0: vec4<f32>, p1: vec4<f32>, p2: vec4<f32>,
                   p3: vec4<f32>) {
    if (l > 0u) {
        let t = nxt + k;
        bw_delta[t][0] = relu_mask(p0, bw_act[k][0]);
        bw_delta[t][1] = relu_mask(p1, bw_act[k][1]);
        bw_delta[t][2] = relu_mask(p2, bw_act[k][2]);
        bw_delta[t][3] = relu_mask(p3, bw_act[k][3]);
    } else {
        bw_store_d_input(row0, rows, 0u, k, p0);
        bw_store_d_input(row0, rows, 1u, k, p1);
        bw_store_d_input(row0, rows, 2u, k, p2);
        bw_store_d_input(row0, rows, 3u, k, p3);
    }
}

// DW_IN_WORKGROUP: zero the workgroup's gradients; the barrier because the
// lanes that zero an entry are not the lanes that accumulate it in every
// shape.
fn bw_zero_dw(lid: u32, lanes: u32) {
    if (DW_IN_WORKGROUP != 0u) {
        for (var p = lid; p < N_PARAMS; p += lanes) {
            bw_dw[p] = vec4<f32>(0.0);
        }
        workgroupBarrier();
    }
}

// Whether this workgroup's gradient slice is its own: the host zeroed
// n_slices > 1 scratch slices and launched no more groups than slices
// (slice 0 of a single slice is the gradients themselves, which the
// backward adds to).
fn own_slice(groups: u32) -> bool {
    return bw_params.n_slices > 1u && groups <= bw_params.n_slices;
}

// A workgroup's sum g for gradient i of its slice: stored where the slice
// is the group's own (zeroed: a zero is left alone), else added (a
// compare-exchange loop where float atomics are emulated).
fn bw_slice_add(i: u32, g: f32, own: bool) {
    if (g != 0.0) {
        if (own) {
            atomicStore(&bw_d_weights[i], g);
        } else {
            atomicAdd(&bw_d_weights[i], g);
        }
    }
}

// DW_IN_WORKGROUP: after every tile's adds (the last layer's barrier), one
// store or atomic per weight per workgroup.
fn bw_flush_dw(slice: u32, lid: u32, lanes: u32, own: bool) {
    if (DW_IN_WORKGROUP != 0u) {
        for (var p = lid; p < N_PARAMS; p += lanes) {
            let q = bw_dw[p];
            bw_slice_add(slice + p, (q.x + q.y) + (q.z + q.w), own);
        }
    }
}

// Rows 4q..4q+3 of four columns of a feature-major tile (a, b, c, d: each
// column's quad q), as four row vectors: a 4x4 transpose.
struct Rows4 {
    r0: vec4<f32>, r1: vec4<f32>, r2: vec4<f32>, r3: vec4<f32>,
}

fn transpose_quads(a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, d: vec4<f32>) -> Rows4 {
    return Rows4(vec4<f32>(a.x, b.x, c.x, d.x), vec4<f32>(a.y, b.y, c.y, d.y),
                 vec4<f32>(a.z, b.z, c.z, d.z), vec4<f32>(a.w, b.w, c.w, d.w));
}

// STORE_DELTAS: the tile's d_{l+1} (tile `cur`, layer l's n_out output
// gradients) and a_l (bw_act) into the split shape's records, all 16 rows
// (the buffers hold the batch rounded up to tiles).
fn bw_store_split(l: u32, row0: u32, cur: u32, n_in: u32, n_out: u32, lid: u32, lanes: u32) {
    if (STORE_DELTAS != 0u) {
        let groups_out = (n_out + 3u) / 4u;
        let d0 = l * WIDTH / 4u;
        for (var e = lid; e < groups_out * QUADS; e += lanes) {
            let g = e / QUADS;
            let q = e % QUADS;
            // Columns 4g..4g+3; those past the layer repeat its last.
            let t = cur + 4u * g;
            let last = cur + n_out - 1u;
            let v = transpose_quads(bw_delta[t][q], bw_delta[min(t + 1u, last)][q], bw_delta[min(t + 2u, last)][q],
                                    bw_delta[min(t + 3u, last)][q]);
            let at = (row0 + 4u * q) * DELTA4 + d0 + g;
            bw_deltas[at] = v.r0;
            bw_deltas[at + DELTA4] = v.r1;
            bw_deltas[at + 2u * DELTA4] = v.r2;
            bw_deltas[at + 3u * DELTA4] = v.r3;
        }
        let groups_in = (n_in + 3u) / 4u;
        let a0 = select((IN4 + (l - 1u) * WIDTH) / 4u, 0u, l == 0u);
        for (var e = lid; e < groups_in * QUADS; e += lanes) {
            let g = e / QUADS;
            let q = e % QUADS;
            let k = 4u * g;
            let last = n_in - 1u;
            let v = transpose_quads(bw_act[k][q], bw_act[min(k + 1u, last)][q], bw_act[min(k + 2u, last)][q],
                                    bw_act[min(k + 3u, last)][q]);
            let at = (row0 + 4u * q) * ACT4 + a0 + g;
            bw_acts[at] = v.r0;
            bw_acts[at + ACT4] = v.r1;
            bw_acts[at + 2u * ACT4] = v.r2;
            bw_acts[at + 3u * ACT4] = v.r3;
        }
    }
}

@compute @workgroup_size(WIDTH)
fn backward(@builtin(local_invocation_index) lid: u32,
            @builtin(workgroup_id) wid: vec3<u32>,
            @builtin(num_workgroups) groups: vec3<u32>) {
    let n = bw_params.n_rows;
    let want_d_input = bw_params.want_d_input != 0u;
    let slice = (wid.x % max(bw_params.n_slices, 1u)) * N_PARAMS;
    bw_zero_dw(lid, WIDTH);
    let n_tiles = (n + ROWS - 1u) / ROWS;
    for (var tile = wid.x; tile < n_tiles; tile += groups.x) {
        let row0 = tile * ROWS;
        let rows = min(ROWS, n - row0);
        bw_load_output_grad_tile(row0, rows, lid, WIDTH);
        var cur = 0u;
        for (var step = 0u; step <= HIDDEN_LAYERS; step++) {
            let l = HIDDEN_LAYERS - step;
            let n_in = layer_in(l);
            let n_out = layer_out(l);
            let w0 = layer_offset(l);
            bw_load_act_tile(l, row0, rows, n_in, lid, WIDTH);
            workgroupBarrier();
            bw_store_split(l, row0, cur, n_in, n_out, lid, WIDTH);
            // dL/dW_l[j][k] += sum_r d[r][j] a[r][k]. Lanes take inputs k (and,
            // when the layer has fewer inputs than lanes, every j_lanes-th
            // output j too), so each lane loads its a[.][k] once and every
            // weight is always the same lane's.
            let k_lanes = min(n_in, WIDTH);
            let j_lanes = WIDTH / k_lanes;
            if (STORE_DELTAS == 0u && lid < k_lanes * j_lanes) {
                for (var k = lid % k_lanes; k < n_in; k += k_lanes) {
                    let a0 = bw_act[k][0];
                    let a1 = bw_act[k][1];
                    let a2 = bw_act[k][2];
                    let a3 = bw_act[k][3];
                    for (var j = lid / k_lanes; j < n_out; j += j_lanes) {
                        let d = cur + j;
                        let q = bw_delta[d][0] * a0 + bw_delta[d][1] * a1 + bw_delta[d][2] * a2 + bw_delta[d][3] * a3;
                        bw_add_weight_grad(slice, w0 + j * n_in + k, q);
                    }
                }
            }
            // d_l[r][k] = (sum_j W[j][k] d[r][j]) [a[r][k] > 0], or dL/dx at l = 0.
            let nxt = MAX_DIM - cur;
            if (l > 0u || want_d_input) {
                for (var k = lid; k < n_in; k += WIDTH) {
                    // Even j into p, odd j into o (two chains, as forward).
                    var p0 = vec4<f32>(0.0);
                    var p1 = vec4<f32>(0.0);
                    var p2 = vec4<f32>(0.0);
                    var p3 = vec4<f32>(0.0);
                    var o0 = vec4<f32>(0.0);
                    var o1 = vec4<f32>(0.0);
                    var o2 = vec4<f32>(0.0);
                    var o3 = vec4<f32>(0.0);
                    var j = 0u;
                    for (; j + 1u < n_out; j += 2u) {
                        let w = bw_w(w0 + j * n_in + k);
                        let v = bw_w(w0 + (j + 1u) * n_in + k);
                        let t = cur + j;
                        p0 += w * bw_delta[t][0];
                        p1 += w * bw_delta[t][1];
                        p2 += w * bw_delta[t][2];
                        p3 += w * bw_delta[t][3];
                        o0 += v * bw_delta[t + 1u][0];
                        o1 += v * bw_delta[t + 1u][1];
                        o2 += v * bw_delta[t + 1u][2];
                        o3 += v * bw_delta[t + 1u][3];
                    }
                    if (j < n_out) {
                        let w = bw_w(w0 + j * n_in + k);
                        let t = cur + j;
                        p0 += w * bw_delta[t][0];
                        p1 += w * bw_delta[t][1];
                        p2 += w * bw_delta[t][2];
                        p3 += w * bw_delta[t][3];
                    }
                    bw_finish_delta(l, row0, rows, nxt, k, p0 + o0, p1 + o1, p2 + o2, p3 + o3);
                }
            }
            // d_l is complete; a_l and d_{l+1} are no longer read.
            workgroupBarrier();
            cur = nxt;
        }
    }
    bw_flush_dw(slice, lid, WIDTH, own_slice(groups.x));
}

// The blocked shape of the backward (see forward_blocked): BLOCKED_LANES
// invocations, each owning four inputs k (ka, ka + L, ka + 2L, ka + 3L) of
// a layer, with their a_l quads in registers. One pass over the outputs j
// loads d[.][j] once and uses it for the four weights' gradients and for
// the four d_l sums: 16 floats and 4 weights loaded per 128 multiply-adds.
// The same sums as `backward` per weight; d_l's in one chain (backward
// uses two: even and odd j).
@compute @workgroup_size(BLOCKED_LANES)
fn backward_blocked(@builtin(local_invocation_index) lid: u32,
                    @builtin(workgroup_id) wid: vec3<u32>,
                    @builtin(num_workgroups) groups: vec3<u32>) {
    let n = bw_params.n_rows;
    let want_d_input = bw_params.want_d_input != 0u;
    let slice = (wid.x % max(bw_params.n_slices, 1u)) * N_PARAMS;
    let L = BLOCKED_LANES;
    bw_zero_dw(lid, L);
    let n_tiles = (n + ROWS - 1u) / ROWS;
    for (var tile = wid.x; tile < n_tiles; tile += groups.x) {
        let row0 = tile * ROWS;
        let rows = min(ROWS, n - row0);
        bw_load_output_grad_tile(row0, rows, lid, L);
        var cur = 0u;
        for (var step = 0u; step <= HIDDEN_LAYERS; step++) {
            let l = HIDDEN_LAYERS - step;
            let n_in = layer_in(l);
            let n_out = layer_out(l);
            let w0 = layer_offset(l);
            bw_load_act_tile(l, row0, rows, n_in, lid, L);
            workgroupBarrier();
            bw_store_split(l, row0, cur, n_in, n_out, lid, L);
            let nxt = MAX_DIM - cur;
            let want_delta = l > 0u || want_d_input;
            for (var k0 = 0u; k0 < n_in; k0 += 4u * L) {
                // Inputs past the layer read input n_in - 1 (in bounds) and
                // are never stored.
                let ka = k0 + lid;
                let kb = ka + L;
                let kc = ka + 2u * L;
                let kd = ka + 3u * L;
                let ca = min(ka, n_in - 1u);
                let cb = min(kb, n_in - 1u);
                let cc = min(kc, n_in - 1u);
                let cdd = min(kd, n_in - 1u);
                let xa0 = bw_act[ca][0]; let xa1 = bw_act[ca][1]; let xa2 = bw_act[ca][2]; let xa3 = bw_act[ca][3];
                let xb0 = bw_act[cb][0]; let xb1 = bw_act[cb][1]; let xb2 = bw_act[cb][2]; let xb3 = bw_act[cb][3];
                let xc0 = bw_act[cc][0]; let xc1 = bw_act[cc][1]; let xc2 = bw_act[cc][2]; let xc3 = bw_act[cc][3];
                let xd0 = bw_act[cdd][0]; let xd1 = bw_act[cdd][1]; let xd2 = bw_act[cdd][2]; let xd3 = bw_act[cdd][3];
                var pa0 = vec4<f32>(0.0); var pa1 = vec4<f32>(0.0); var pa2 = vec4<f32>(0.0); var pa3 = vec4<f32>(0.0);
                var pb0 = vec4<f32>(0.0); var pb1 = vec4<f32>(0.0); var pb2 = vec4<f32>(0.0); var pb3 = vec4<f32>(0.0);
                var pc0 = vec4<f32>(0.0); var pc1 = vec4<f32>(0.0); var pc2 = vec4<f32>(0.0); var pc3 = vec4<f32>(0.0);
                var pd0 = vec4<f32>(0.0); var pd1 = vec4<f32>(0.0); var pd2 = vec4<f32>(0.0); var pd3 = vec4<f32>(0.0);
                for (var j = 0u; j < n_out; j++) {
                    let t = cur + j;
                    let d0 = bw_delta[t][0];
                    let d1 = bw_delta[t][1];
                    let d2 = bw_delta[t][2];
                    let d3 = bw_delta[t][3];
                    // dL/dW_l[j][k] += sum_r d[r][j] a[r][k].
                    let row = w0 + j * n_in;
                    if (STORE_DELTAS == 0u) {
                        if (ka < n_in) { bw_add_weight_grad(slice, row + ka, d0 * xa0 + d1 * xa1 + d2 * xa2 + d3 * xa3); }
                        if (kb < n_in) { bw_add_weight_grad(slice, row + kb, d0 * xb0 + d1 * xb1 + d2 * xb2 + d3 * xb3); }
                        if (kc < n_in) { bw_add_weight_grad(slice, row + kc, d0 * xc0 + d1 * xc1 + d2 * xc2 + d3 * xc3); }
                        if (kd < n_in) { bw_add_weight_grad(slice, row + kd, d0 * xd0 + d1 * xd1 + d2 * xd2 + d3 * xd3); }
                    }
                    // p[r][k] += W[j][k] d[r][j].
                    if (want_delta) {
                        let wa = bw_w(row + ca);
                        let wb = bw_w(row + cb);
                        let wc = bw_w(row + cc);
                        let wd = bw_w(row + cdd);
                        pa0 += wa * d0; pa1 += wa * d1; pa2 += wa * d2; pa3 += wa * d3;
                        pb0 += wb * d0; pb1 += wb * d1; pb2 += wb * d2; pb3 += wb * d3;
                        pc0 += wc * d0; pc1 += wc * d1; pc2 += wc * d2; pc3 += wc * d3;
                        pd0 += wd * d0; pd1 += wd * d1; pd2 += wd * d2; pd3 += wd * d3;
                    }
                }
                if (want_delta) {
                    if (ka < n_in) { bw_finish_delta(l, row0, rows, nxt, ka, pa0, pa1, pa2, pa3); }
                    if (kb < n_in) { bw_finish_delta(l, row0, rows, nxt, kb, pb0, pb1, pb2, pb3); }
                    if (kc < n_in) { bw_finish_delta(l, row0, rows, nxt, kc, pc0, pc1, pc2, pc3); }
                    if (kd < n_in) { bw_finish_delta(l, row0, rows, nxt, kd, pd0, pd1, pd2, pd3); }
                }
            }
            // d_l is complete; a_l and d_{l+1} are no longer read.
            workgroupBarrier();
            cur = nxt;
        }
    }
    bw_flush_dw(slice, lid, L, own_slice(groups.x));
}

// The wide shape of the backward (see forward_wide): backward_blocked's
// work (four consecutive inputs k of a layer an invocation, their a_l rows
// in registers, one pass over the outputs j using d[.][j] for the four
// weights' gradients and the four d_l sums) on tiles of 16 scalar rows,
// which LLVM vectorises 8 or 16 wide. A weight's 16 products are summed
// per quad, as `backward` sums them (bw_add_weight_grad takes a vec4).
// The split shape (STORE_DELTAS) has no wide kernel.
var<workgroup> wb_delta: array<Rows16, 2u * MAX_DIM>;
var<workgroup> wb_act: array<Rows16, MAX_DIM>;

// backward_wide's view of the record (bw_record's binding): a tile's
// column is one Rows16.
@group(0) @binding(2) var<storage, read> bw_record_rows: array<Rows16>;

// v where row r is in the batch, else 0.
fn in_batch(rows: u32, r: u32, v: f32) -> f32 {
    return select(0.0, v, r < rows);
}

// The tile's rows of a column, 0 past the batch (where the record may
// hold anything: a forward's partial tile need not write them).
fn wb_record(row0: u32, rows: u32, col: u32) -> Rows16 {
    let a = bw_record_rows[row0 / ROWS * RECORD + col];
    if (rows == ROWS) {
        return a;
    }
    return Rows16(in_batch(rows, 0u, a.r0), in_batch(rows, 1u, a.r1),
        in_batch(rows, 2u, a.r2), in_batch(rows, 3u, a.r3),
        in_batch(rows, 4u, a.r4), in_batch(rows, 5u, a.r5),
        in_batch(rows, 6u, a.r6), in_batch(rows, 7u, a.r7),
        in_batch(rows, 8u, a.r8), in_batch(rows, 9u, a.r9),
        in_batch(rows, 10u, a.r10), in_batch(rows, 11u, a.r11),
        in_batch(rows, 12u, a.r12), in_batch(rows, 13u, a.r13),
        in_batch(rows, 14u, a.r14), in_batch(rows, 15u, a.r15));
}

// dL/dy[row0 + r][j] act'(z), 0 past the batch.
fn wb_dz(row0: u32, rows: u32, r: u32, j: u32, z: f32) -> f32 {
    if (r < rows) {
        return bw_d_output[(row0 + r) * OUT_DIM + j] * output_derivative(z);
    }
    return 0.0;
}

// d_{H+1} = dL/dz for output j of the tile's rows, 0 past the batch.
fn wb_output_grad(row0: u32, rows: u32, j: u32) -> Rows16 {
    let z = wb_record(row0, rows, HIDDEN_LAYERS * WIDTH + j);
    return Rows16(wb_dz(row0, rows, 0u, j, z.r0), wb_dz(row0, rows, 1u, j, z.r1),
        wb_dz(row0, rows, 2u, j, z.r2), wb_dz(row0, rows, 3u, j, z.r3),
        wb_dz(row0, rows, 4u, j, z.r4), wb_dz(row0, rows, 5u, j, z.r5),
        wb_dz(row0, rows, 6u, j, z.r6), wb_dz(row0, rows, 7u, j, z.r7),
        wb_dz(row0, rows, 8u, j, z.r8), wb_dz(row0, rows, 9u, j, z.r9),
        wb_dz(row0, rows, 10u, j, z.r10), wb_dz(row0, rows, 11u, j, z.r11),
        wb_dz(row0, rows, 12u, j, z.r12), wb_dz(row0, rows, 13u, j, z.r13),
        wb_dz(row0, rows, 14u, j, z.r14), wb_dz(row0, rows, 15u, j, z.r15));
}

// x[row0 + r][k], 0 past the batch.
fn wb_x(row0: u32, rows: u32, r: u32, k: u32) -> f32 {
    if (r < rows) {
        return bw_input[(row0 + r) * IN_DIM + k];
    }
    return 0.0;
}

// a_l for input k of the tile's rows: the input (l = 0) or the record, 0
// past the batch.
fn wb_layer_input(l: u32, row0: u32, rows: u32, k: u32) -> Rows16 {
    if (l > 0u) {
        return wb_record(row0, rows, (l - 1u) * WIDTH + k);
    }
    return Rows16(wb_x(row0, rows, 0u, k), wb_x(row0, rows, 1u, k),
        wb_x(row0, rows, 2u, k), wb_x(row0, rows, 3u, k),
        wb_x(row0, rows, 4u, k), wb_x(row0, rows, 5u, k),
        wb_x(row0, rows, 6u, k), wb_x(row0, rows, 7u, k),
        wb_x(row0, rows, 8u, k), wb_x(row0, rows, 9u, k),
        wb_x(row0, rows, 10u, k), wb_x(row0, rows, 11u, k),
        wb_x(row0, rows, 12u, k), wb_x(row0, rows, 13u, k),
        wb_x(row0, rows, 14u, k), wb_x(row0, rows, 15u, k));
}

// g where a > 0, else 0 (relu'(z) = [a > 0]), row by row.
fn relu_mask16(g: Rows16, a: Rows16) -> Rows16 {
    return Rows16(select(0.0, g.r0, a.r0 > 0.0), select(0.0, g.r1, a.r1 > 0.0),
        select(0.0, g.r2, a.r2 > 0.0), select(0.0, g.r3, a.r3 > 0.0),
        select(0.0, g.r4, a.r4 > 0.0), select(0.0, g.r5, a.r5 > 0.0),
        select(0.0, g.r6, a.r6 > 0.0), select(0.0, g.r7, a.r7 > 0.0),
        select(0.0, g.r8, a.r8 > 0.0), select(0.0, g.r9, a.r9 > 0.0),
        select(0.0, g.r10, a.r10 > 0.0), select(0.0, g.r11, a.r11 > 0.0),
        select(0.0, g.r12, a.r12 > 0.0), select(0.0, g.r13, a.r13 > 0.0),
        select(0.0, g.r14, a.r14 > 0.0), select(0.0, g.r15, a.r15 > 0.0));
}

// sum_r d[r] a[r], summed per quad: component i holds rows i, i + 4,
// i + 8, i + 12 (the lanes backward's order).
fn dot_quads(d: Rows16, a: Rows16) -> vec4<f32> {
    return vec4<f32>(
        ((d.r0 * a.r0 + d.r4 * a.r4) + d.r8 * a.r8) + d.r12 * a.r12,
        ((d.r1 * a.r1 + d.r5 * a.r5) + d.r9 * a.r9) + d.r13 * a.r13,
        ((d.r2 * a.r2 + d.r6 * a.r6) + d.r10 * a.r10) + d.r14 * a.r14,
        ((d.r3 * a.r3 + d.r7 * a.r7) + d.r11 * a.r11) + d.r15 * a.r15);
}

fn wb_store_d_input(row0: u32, rows: u32, r: u32, k: u32, v: f32) {
    if (r < rows) {
        bw_d_input[(row0 + r) * IN_DIM + k] = v;
    }
}

// d_l for input k from p = sum_j W[j][k] d[.][j]: masked by relu' into
// tile `nxt`, or (l = 0) stored as dL/dx.
fn wb_finish_delta(l: u32, row0: u32, rows: u32, nxt: u32, k: u32, p: Rows16) {
    if (l > 0u) {
        wb_delta[nxt + k] = relu_mask16(p, wb_act[k]);
    } else {
        wb_store_d_input(row0, rows, 0u, k, p.r0);
        wb_store_d_input(row0, rows, 1u, k, p.r1);
        wb_store_d_input(row0, rows, 2u, k, p.r2);
        wb_store_d_input(row0, rows, 3u, k, p.r3);
        wb_store_d_input(row0, rows, 4u, k, p.r4);
        wb_store_d_input(row0, rows, 5u, k, p.r5);
        wb_store_d_input(row0, rows, 6u, k, p.r6);
        wb_store_d_input(row0, rows, 7u, k, p.r7);
        wb_store_d_input(row0, rows, 8u, k, p.r8);
        wb_store_d_input(row0, rows, 9u, k, p.r9);
        wb_store_d_input(row0, rows, 10u, k, p.r10);
        wb_store_d_input(row0, rows, 11u, k, p.r11);
        wb_store_d_input(row0, rows, 12u, k, p.r12);
        wb_store_d_input(row0, rows, 13u, k, p.r13);
        wb_store_d_input(row0, rows, 14u, k, p.r14);
        wb_store_d_input(row0, rows, 15u, k, p.r15);
    }
}

// x * v, row by row.
fn scale16(x: f32, v: Rows16) -> Rows16 {
    return Rows16(x * v.r0, x * v.r1, x * v.r2, x * v.r3,
        x * v.r4, x * v.r5, x * v.r6, x * v.r7,
        x * v.r8, x * v.r9, x * v.r10, x * v.r11,
        x * v.r12, x * v.r13, x * v.r14, x * v.r15);
}

fn add16(a: Rows16, b: Rows16) -> Rows16 {
    return Rows16(a.r0 + b.r0, a.r1 + b.r1, a.r2 + b.r2, a.r3 + b.r3,
        a.r4 + b.r4, a.r5 + b.r5, a.r6 + b.r6, a.r7 + b.r7,
        a.r8 + b.r8, a.r9 + b.r9, a.r10 + b.r10, a.r11 + b.r11,
        a.r12 + b.r12, a.r13 + b.r13, a.r14 + b.r14, a.r15 + b.r15);
}

// WB_DW_BLOCKS16: the layer's input tile row-major, row r's inputs
// 16 b .. 16 b + 15 at wb_act_by_row[r WB_BLOCKS + b], four vec4s (wb_act
// holds it feature-major, as the deltas want it).
var<workgroup> wb_act_by_row: array<array<vec4<f32>, 4>, max(1u, WB_DW_BLOCKS16 * ROWS * WB_BLOCKS)>;
// WB_DW_BLOCKS16: the workgroup's weight gradients, weights 16 q .. 16 q +
// 15 a Rows16 (bw_dw unused). One struct per block, so that its
// read-modify-write is one 16-float access LLVM vectorises whole (bw_dw's
// vec4s at q, q + 1, ... are u32 index sums it cannot prove adjacent, and
// four vec4 accesses made it vectorise the whole block 4 wide).
var<workgroup> wb_dw16: array<Rows16, max(1u, WB_DW_BLOCKS16 * N_PARAMS / 16u)>;

// Inputs k .. k + 3 (k a multiple of 4; x their rows as rows_of_four
// gives them) into the row-major tile: 16 vec4 stores, once per layer and
// tile (16 scalar stores per input cost ~8% of the `mlp train w64 wide`
// workload on PoCL: the store queue filled).
fn wb_store_by_row(k: u32, x: Quads16) {
    let b = k / 16u;
    let q = k % 16u / 4u;
    wb_act_by_row[b][q] = x.q0;
    wb_act_by_row[WB_BLOCKS + b][q] = x.q1;
    wb_act_by_row[2u * WB_BLOCKS + b][q] = x.q2;
    wb_act_by_row[3u * WB_BLOCKS + b][q] = x.q3;
    wb_act_by_row[4u * WB_BLOCKS + b][q] = x.q4;
    wb_act_by_row[5u * WB_BLOCKS + b][q] = x.q5;
    wb_act_by_row[6u * WB_BLOCKS + b][q] = x.q6;
    wb_act_by_row[7u * WB_BLOCKS + b][q] = x.q7;
    wb_act_by_row[8u * WB_BLOCKS + b][q] = x.q8;
    wb_act_by_row[9u * WB_BLOCKS + b][q] = x.q9;
    wb_act_by_row[10u * WB_BLOCKS + b][q] = x.q10;
    wb_act_by_row[11u * WB_BLOCKS + b][q] = x.q11;
    wb_act_by_row[12u * WB_BLOCKS + b][q] = x.q12;
    wb_act_by_row[13u * WB_BLOCKS + b][q] = x.q13;
    wb_act_by_row[14u * WB_BLOCKS + b][q] = x.q14;
    wb_act_by_row[15u * WB_BLOCKS + b][q] = x.q15;
}

// a_l[r][16 b .. 16 b + 15]: 16 consecutive floats.
fn wb_row_block(r: u32, b: u32) -> Rows16 {
    let i = r * WB_BLOCKS + b;
    let v0 = wb_act_by_row[i][0];
    let v1 = wb_act_by_row[i][1];
    let v2 = wb_act_by_row[i][2];
    let v3 = wb_act_by_row[i][3];
    return Rows16(v0.x, v0.y, v0.z, v0.w, v1.x, v1.y, v1.z, v1.w,
        v2.x, v2.y, v2.z, v2.w, v3.x, v3.y, v3.z, v3.w);
}

// WB_DW_BLOCKS16: dL/dW_l[j][16 b + c] += sum_r d[r][j] a_l[r][16 b + c]
// (c = 0..15) for every block (j, b) of the layer, a block per invocation
// at a time: the outer products of d's column j with the tile's rows,
// each a broadcast d[r][j] times 16 consecutive a_l (two 8-wide FMAs on
// PoCL, whose LLVM prefers 256-bit vectors on AVX-512 CPUs), in four
// chains of four rows so that an FMA waits on the one four back. The
// by-input shape issues a 4-wide FMA per row for four weights, twice the
// FMA instructions per weight.
fn wb_dw_blocks16(w0: u32, cur: u32, n_in: u32, n_out: u32, lid: u32, lanes: u32) {
    // Items t = lid, lid + lanes, ...: block b = t % blocks of row j =
    // t / blocks, stepped without a division per item.
    let blocks = n_in / 16u;
    let dj = lanes / blocks;
    let db = lanes % blocks;
    var j = lid / blocks;
    var b = lid % blocks;
    while (j < n_out) {
        let d = wb_delta[cur + j];
        var c0 = scale16(d.r0, wb_row_block(0u, b));
        var c1 = scale16(d.r1, wb_row_block(1u, b));
        var c2 = scale16(d.r2, wb_row_block(2u, b));
        var c3 = scale16(d.r3, wb_row_block(3u, b));
        c0 = mad16(c0, d.r4, wb_row_block(4u, b));
        c1 = mad16(c1, d.r5, wb_row_block(5u, b));
        c2 = mad16(c2, d.r6, wb_row_block(6u, b));
        c3 = mad16(c3, d.r7, wb_row_block(7u, b));
        c0 = mad16(c0, d.r8, wb_row_block(8u, b));
        c1 = mad16(c1, d.r9, wb_row_block(9u, b));
        c2 = mad16(c2, d.r10, wb_row_block(10u, b));
        c3 = mad16(c3, d.r11, wb_row_block(11u, b));
        c0 = mad16(c0, d.r12, wb_row_block(12u, b));
        c1 = mad16(c1, d.r13, wb_row_block(13u, b));
        c2 = mad16(c2, d.r14, wb_row_block(14u, b));
        c3 = mad16(c3, d.r15, wb_row_block(15u, b));
        // Weights 16 b .. 16 b + 15 of row j (the row starts on a whole
        // block, as every layer does).
        let q = (w0 + j * n_in) / 16u + b;
        wb_dw16[q] = add16(wb_dw16[q], add16(add16(c0, c1), add16(c2, c3)));
        b += db;
        j += dj;
        if (b >= blocks) {
            b -= blocks;
            j += 1u;
        }
    }
}

// WB_DW_BLOCKS16: zero the N_PARAMS / 16 blocks.
fn wb_zero_dw16(lid: u32, lanes: u32) {
    for (var q = lid; q < N_PARAMS / 16u; q += lanes) {
        wb_dw16[q] = Rows16();
    }
    workgroupBarrier();
}

// WB_DW_BLOCKS16: after every tile's adds, one store or atomic per weight
// per workgroup (weights 16 q .. 16 q + 15 are wb_dw16[q]).
fn wb_flush_dw16(slice: u32, lid: u32, lanes: u32, own: bool) {
    for (var q = lid; q < N_PARAMS / 16u; q += lanes) {
        let g = wb_dw16[q];
        let p = slice + 16u * q;
        bw_slice_add(p, g.r0, own);
        bw_slice_add(p + 1u, g.r1, own);
        bw_slice_add(p + 2u, g.r2, own);
        bw_slice_add(p + 3u, g.r3, own);
        bw_slice_add(p + 4u, g.r4, own);
        bw_slice_add(p + 5u, g.r5, own);
        bw_slice_add(p + 6u, g.r6, own);
        bw_slice_add(p + 7u, g.r7, own);
        bw_slice_add(p + 8u, g.r8, own);
        bw_slice_add(p + 9u, g.r9, own);
        bw_slice_add(p + 10u, g.r10, own);
        bw_slice_add(p + 11u, g.r11, own);
        bw_slice_add(p + 12u, g.r12, own);
        bw_slice_add(p + 13u, g.r13, own);
        bw_slice_add(p + 14u, g.r14, own);
        bw_slice_add(p + 15u, g.r15, own);
    }
}

// 16 vec4s: row r of four columns of a tile (WB_DW_BY_INPUT).
struct Quads16 {
    q0: vec4<f32>, q1: vec4<f32>, q2: vec4<f32>, q3: vec4<f32>,
    q4: vec4<f32>, q5: vec4<f32>, q6: vec4<f32>, q7: vec4<f32>,
    q8: vec4<f32>, q9: vec4<f32>, q10: vec4<f32>, q11: vec4<f32>,
    q12: vec4<f32>, q13: vec4<f32>, q14: vec4<f32>, q15: vec4<f32>,
}

// Columns a, b, c, d of the tile's 16 rows as rows of four: a 16x4 transpose.
fn rows_of_four(a: Rows16, b: Rows16, c: Rows16, d: Rows16) -> Quads16 {
    return Quads16(vec4<f32>(a.r0, b.r0, c.r0, d.r0), vec4<f32>(a.r1, b.r1, c.r1, d.r1),
        vec4<f32>(a.r2, b.r2, c.r2, d.r2), vec4<f32>(a.r3, b.r3, c.r3, d.r3),
        vec4<f32>(a.r4, b.r4, c.r4, d.r4), vec4<f32>(a.r5, b.r5, c.r5, d.r5),
        vec4<f32>(a.r6, b.r6, c.r6, d.r6), vec4<f32>(a.r7, b.r7, c.r7, d.r7),
        vec4<f32>(a.r8, b.r8, c.r8, d.r8), vec4<f32>(a.r9, b.r9, c.r9, d.r9),
        vec4<f32>(a.r10, b.r10, c.r10, d.r10), vec4<f32>(a.r11, b.r11, c.r11, d.r11),
        vec4<f32>(a.r12, b.r12, c.r12, d.r12), vec4<f32>(a.r13, b.r13, c.r13, d.r13),
        vec4<f32>(a.r14, b.r14, c.r14, d.r14), vec4<f32>(a.r15, b.r15, c.r15, d.r15));
}

// sum_r d[r] x[r] over the tile's rows, x[r] four inputs' a_l[r]: four
// weights' gradients at once, in two chains (even and odd rows) so that
// each multiply-add waits on the one two back.
fn dw_by_input(d: Rows16, x: Quads16) -> vec4<f32> {
    var even = d.r0 * x.q0;
    var odd = d.r1 * x.q1;
    even += d.r2 * x.q2; odd += d.r3 * x.q3;
    even += d.r4 * x.q4; odd += d.r5 * x.q5;
    even += d.r6 * x.q6; odd += d.r7 * x.q7;
    even += d.r8 * x.q8; odd += d.r9 * x.q9;
    even += d.r10 * x.q10; odd += d.r11 * x.q11;
    even += d.r12 * x.q12; odd += d.r13 * x.q13;
    even += d.r14 * x.q14; odd += d.r15 * x.q15;
    return even + odd;
}

// WB_DW_BY_INPUT: zero the N_PARAMS / 4 vec4s used.
fn wb_zero_dw_by_input(lid: u32, lanes: u32) {
    for (var q = lid; q < N_PARAMS / 4u; q += lanes) {
        bw_dw[q] = vec4<f32>(0.0);
    }
    workgroupBarrier();
}

// WB_DW_BY_INPUT: after every tile's adds, one store or atomic per weight
// per workgroup (weights 4q..4q+3 are bw_dw[q]).
fn wb_flush_dw_by_input(slice: u32, lid: u32, lanes: u32, own: bool) {
    for (var q = lid; q < N_PARAMS / 4u; q += lanes) {
        let g = bw_dw[q];
        let p = slice + 4u * q;
        bw_slice_add(p, g.x, own);
        bw_slice_add(p + 1u, g.y, own);
        bw_slice_add(p + 2u, g.z, own);
        bw_slice_add(p + 3u, g.w, own);
    }
}

// Workgroup gradients in backward_wide (DW_IN_WORKGROUP): by default each
// weight's vec4 of row-quad partial sums, as the other backwards, which
// costs four vec4 read-modify-writes of workgroup memory per output j for
// an invocation's four weights and N_PARAMS vec4s (101 KB for the colour
// net: more than a CPU core's L1). With WB_DW_BY_INPUT the invocation
// keeps its four inputs' rows transposed (row r of the four columns a
// vec4) and adds sum_r d[r][j] a_l[r][k..k+3] into one vec4 holding the
// four weights: one read-modify-write per j and a quarter of the memory.
// With WB_DW_BLOCKS16 (the same memory) the weight gradients leave the
// pass over j for a pass of their own over 16-weight blocks
// (wb_dw_blocks16), and the pass over j forms the deltas only.
@compute @workgroup_size(BLOCKED_LANES)
fn backward_wide(@builtin(local_invocation_index) lid: u32,
                 @builtin(workgroup_id) wid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let n = bw_params.n_rows;
    let want_d_input = bw_params.want_d_input != 0u;
    let slice = (wid.x % max(bw_params.n_slices, 1u)) * N_PARAMS;
    let L = BLOCKED_LANES;
    if (WB_DW_BLOCKS16 != 0u) {
        wb_zero_dw16(lid, L);
    } else if (WB_DW_BY_INPUT != 0u) {
        wb_zero_dw_by_input(lid, L);
    } else {
        bw_zero_dw(lid, L);
    }
    let n_tiles = (n + ROWS - 1u) / ROWS;
    for (var tile = wid.x; tile < n_tiles; tile += groups.x) {
        let row0 = tile * ROWS;
        let rows = min(ROWS, n - row0);
        for (var j = lid; j < OUT_DIM; j += L) {
            wb_delta[j] = wb_output_grad(row0, rows, j);
        }
        var cur = 0u;
        for (var step = 0u; step <= HIDDEN_LAYERS; step++) {
            let l = HIDDEN_LAYERS - step;
            let n_in = layer_in(l);
            let n_out = layer_out(l);
            let w0 = layer_offset(l);
            if (WB_DW_BLOCKS16 != 0u) {
                // Four consecutive inputs an invocation (n_in is whole
                // blocks of 16), transposed to rows of four for the
                // row-major tile.
                for (var k = 4u * lid; k < n_in; k += 4u * L) {
                    let xa = wb_layer_input(l, row0, rows, k);
                    let xb = wb_layer_input(l, row0, rows, k + 1u);
                    let xc = wb_layer_input(l, row0, rows, k + 2u);
                    let xd = wb_layer_input(l, row0, rows, k + 3u);
                    wb_act[k] = xa;
                    wb_act[k + 1u] = xb;
                    wb_act[k + 2u] = xc;
                    wb_act[k + 3u] = xd;
                    wb_store_by_row(k, rows_of_four(xa, xb, xc, xd));
                }
            } else {
                for (var k = lid; k < n_in; k += L) {
                    wb_act[k] = wb_layer_input(l, row0, rows, k);
                }
            }
            workgroupBarrier();
            let nxt = MAX_DIM - cur;
            let want_delta = l > 0u || want_d_input;
            // The weight gradients in their own pass (WB_DW_BLOCKS16) or
            // in the deltas' pass over j.
            let dw_by_j = WB_DW_BLOCKS16 == 0u;
            if (WB_DW_BLOCKS16 != 0u) {
                wb_dw_blocks16(w0, cur, n_in, n_out, lid, L);
            }
            for (var k = 4u * lid; k < n_in && (want_delta || dw_by_j); k += 4u * L) {
                // Inputs past the layer read input n_in - 1 (in bounds)
                // and are never stored.
                let kb = min(k + 1u, n_in - 1u);
                let kc = min(k + 2u, n_in - 1u);
                let kd = min(k + 3u, n_in - 1u);
                let xa = wb_act[k];
                let xb = wb_act[kb];
                let xc = wb_act[kc];
                let xd = wb_act[kd];
                let x4 = rows_of_four(xa, xb, xc, xd);
                var pa = Rows16();
                var pb = Rows16();
                var pc = Rows16();
                var pd = Rows16();
                for (var j = 0u; j < n_out; j++) {
                    let d = wb_delta[cur + j];
                    // dL/dW_l[j][k] += sum_r d[r][j] a[r][k].
                    let row = w0 + j * n_in;
                    if (dw_by_j && WB_DW_BY_INPUT != 0u) {
                        bw_dw[(row + k) / 4u] += dw_by_input(d, x4);
                    } else if (dw_by_j) {
                        bw_add_weight_grad(slice, row + k, dot_quads(d, xa));
                        if (k + 1u < n_in) { bw_add_weight_grad(slice, row + k + 1u, dot_quads(d, xb)); }
                        if (k + 2u < n_in) { bw_add_weight_grad(slice, row + k + 2u, dot_quads(d, xc)); }
                        if (k + 3u < n_in) { bw_add_weight_grad(slice, row + k + 3u, dot_quads(d, xd)); }
                    }
                    // p[r][k] += W[j][k] d[r][j].
                    if (want_delta) {
                        pa = mad16(pa, bw_w(row + k), d);
                        pb = mad16(pb, bw_w(row + kb), d);
                        pc = mad16(pc, bw_w(row + kc), d);
                        pd = mad16(pd, bw_w(row + kd), d);
                    }
                }
                if (want_delta) {
                    wb_finish_delta(l, row0, rows, nxt, k, pa);
                    if (k + 1u < n_in) { wb_finish_delta(l, row0, rows, nxt, k + 1u, pb); }
                    if (k + 2u < n_in) { wb_finish_delta(l, row0, rows, nxt, k + 2u, pc); }
                    if (k + 3u < n_in) { wb_finish_delta(l, row0, rows, nxt, k + 3u, pd); }
                }
            }
            // d_l is complete; a_l and d_{l+1} are no longer read.
            workgroupBarrier();
            cur = nxt;
        }
    }
    let own = own_slice(groups.x);
    if (WB_DW_BLOCKS16 != 0u) {
        wb_flush_dw16(slice, lid, L, own);
    } else if (WB_DW_BY_INPUT != 0u) {
        wb_flush_dw_by_input(slice, lid, L, own);
    } else {
        bw_flush_dw(slice, lid, L, own);
    }
}

// The baseline backward: one invocation per sample, one atomic per weight
// per sample.
@compute @workgroup_size(NAIVE_WORKGROUP_SIZE)
fn backward_naive(@builtin(global_invocation_id) gid: vec3<u32>,
                  @builtin(workgroup_id) wid: vec3<u32>,
                  @builtin(num_workgroups) groups: vec3<u32>) {
    let n = bw_params.n_rows;
    let want_d_input = bw_params.want_d_input != 0u;
    let slice = (wid.x % max(bw_params.n_slices, 1u)) * N_PARAMS;
    let stride = groups.x * NAIVE_WORKGROUP_SIZE;
    // Outside the loop, as in `forward`.
    var d: array<f32, NAIVE_MAX_DIM>;
    var prev: array<f32, NAIVE_MAX_DIM>;
    for (var s = gid.x; s < n; s += stride) {
        for (var j = 0u; j < OUT_DIM; j++) {
            let z = bw_record[record_at(s, HIDDEN_LAYERS * WIDTH + j)];
            d[j] = bw_d_output[s * OUT_DIM + j] * output_derivative(z);
        }
        for (var step = 0u; step <= HIDDEN_LAYERS; step++) {
            let l = HIDDEN_LAYERS - step;
            let n_in = layer_in(l);
            let n_out = layer_out(l);
            let w0 = layer_offset(l);
            for (var k = 0u; k < n_in; k++) {
                var a = 0.0;
                if (l == 0u) {
                    a = bw_input[s * IN_DIM + k];
                } else {
                    a = bw_record[record_at(s, (l - 1u) * WIDTH + k)];
                }
                for (var j = 0u; j < n_out; j++) {
                    let g = d[j] * a;
                    if (g != 0.0) {
                        atomicAdd(&bw_d_weights[slice + w0 + j * n_in + k], g);
                    }
                }
                if (l > 0u || want_d_input) {
                    var acc = 0.0;
                    for (var j = 0u; j < n_out; j++) {
                        acc += bw_w(w0 + j * n_in + k) * d[j];
                    }
                    if (l > 0u) {
                        prev[k] = select(0.0, acc, a > 0.0);
                    } else {
                        bw_d_input[s * IN_DIM + k] = acc;
                    }
                }
            }
            for (var k = 0u; k < n_in; k++) {
                d[k] = prev[k];
            }
        }
    }
}

// ------------------------------------------------ weight gradients (split)

// The split shape (STORE_DELTAS = 1): the backward computes only the data
// gradients and writes every layer's d_{l+1} and a_l (bw_deltas, bw_acts:
// rows of vec4s of four columns); this pass then forms dL/dW_l = sum_r
// d_{l+1}[r] a_l[r]^T over the batch, as tiny-cuda-nn computes its weight
// gradients with separate GEMMs. Each invocation owns a block of 4
// outputs j x 8 inputs k of one layer (blocks numbered layer by layer,
// row-major in a layer) and one slice of rows (s = workgroup_id.y of
// n_slices: rows [s c, s c + c) of the batch rounded up to tiles, c =
// ceil(rows / n_slices)); it keeps the block's 32 sums in registers (per
// row three vec4 loads for 32 multiply-adds; the fused backward instead
// re-reads and re-writes each weight's sum every 16 rows) and writes them
// into its slice, which reduce_slices adds in slice order. Every entry of
// every slice is written (0 for an empty slice), so the slices need no
// zeroing. Depth of a weight's sum: c + n_slices + 1.

@group(0) @binding(0) var<storage, read> wg_acts: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> wg_deltas: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> wg_slices: array<f32>;
@group(0) @binding(3) var<uniform> wg_params: MlpParams;

// Blocks of layer l's [n_out x n_in] matrix.
fn wg_blocks(l: u32) -> u32 {
    return ((layer_out(l) + 3u) / 4u) * ((layer_in(l) + 7u) / 8u);
}

// Sums g (inputs k0..k0+3) of output j into the slice, those inside the layer.
fn wg_store(base: u32, j: u32, n_out: u32, k0: u32, n_in: u32, g: vec4<f32>) {
    if (j < n_out) {
        let at = base + j * n_in + k0;
        if (k0 < n_in) { wg_slices[at] = g.x; }
        if (k0 + 1u < n_in) { wg_slices[at + 1u] = g.y; }
        if (k0 + 2u < n_in) { wg_slices[at + 2u] = g.z; }
        if (k0 + 3u < n_in) { wg_slices[at + 3u] = g.w; }
    }
}

@compute @workgroup_size(WG_WORKGROUP_SIZE)
fn weight_grad(@builtin(global_invocation_id) gid: vec3<u32>,
               @builtin(workgroup_id) wid: vec3<u32>) {
    // The invocation's layer and block in it; spare invocations return.
    var b = gid.x;
    var l = 0u;
    for (; l <= HIDDEN_LAYERS; l++) {
        let nb = wg_blocks(l);
        if (b < nb) {
            break;
        }
        b -= nb;
    }
    if (l > HIDDEN_LAYERS) {
        return;
    }
    let n_in = layer_in(l);
    let n_out = layer_out(l);
    let k_blocks = (n_in + 7u) / 8u;
    let j0 = (b / k_blocks) * 4u;
    let k0 = (b % k_blocks) * 8u;
    let rows = ROWS * ((wg_params.n_rows + ROWS - 1u) / ROWS);
    let n_slices = max(wg_params.n_slices, 1u);
    let chunk = (rows + n_slices - 1u) / n_slices;
    let r0 = min(wid.y * chunk, rows);
    let r1 = min(r0 + chunk, rows);
    // The block's vec4 columns: inputs k0..k0+3 and k0+4..k0+7 (the second
    // clamped to the layer's last group: its sums are never stored past
    // the layer), outputs j0..j0+3.
    let a0 = select((IN4 + (l - 1u) * WIDTH) / 4u, 0u, l == 0u);
    let lo = a0 + k0 / 4u;
    let hi = a0 + min(k0 / 4u + 1u, (n_in + 3u) / 4u - 1u);
    let dg = (l * WIDTH + j0) / 4u;
    var g0 = vec4<f32>(0.0); var h0 = vec4<f32>(0.0);
    var g1 = vec4<f32>(0.0); var h1 = vec4<f32>(0.0);
    var g2 = vec4<f32>(0.0); var h2 = vec4<f32>(0.0);
    var g3 = vec4<f32>(0.0); var h3 = vec4<f32>(0.0);
    for (var r = r0; r < r1; r++) {
        // dL/dW[j][k] += d[r][j] a[r][k].
        let xa = wg_acts[r * ACT4 + lo];
        let xb = wg_acts[r * ACT4 + hi];
        let d = wg_deltas[r * DELTA4 + dg];
        g0 += d.x * xa; h0 += d.x * xb;
        g1 += d.y * xa; h1 += d.y * xb;
        g2 += d.z * xa; h2 += d.z * xb;
        g3 += d.w * xa; h3 += d.w * xb;
    }
    let base = wid.y * N_PARAMS + layer_offset(l);
    wg_store(base, j0, n_out, k0, n_in, g0); wg_store(base, j0, n_out, k0 + 4u, n_in, h0);
    wg_store(base, j0 + 1u, n_out, k0, n_in, g1); wg_store(base, j0 + 1u, n_out, k0 + 4u, n_in, h1);
    wg_store(base, j0 + 2u, n_out, k0, n_in, g2); wg_store(base, j0 + 2u, n_out, k0 + 4u, n_in, h2);
    wg_store(base, j0 + 3u, n_out, k0, n_in, g3); wg_store(base, j0 + 3u, n_out, k0 + 4u, n_in, h3);
}

// ------------------------------------------------------ slice reduction

@group(0) @binding(0) var<storage, read> rd_slices: array<f32>;
@group(0) @binding(1) var<storage, read_write> rd_d_weights: array<f32>;
@group(0) @binding(2) var<uniform> rd_params: MlpParams;

// dL/dW[p] += sum_i slices[i * N_PARAMS + p], i = 0..n_slices.
@compute @workgroup_size(REDUCE_WORKGROUP_SIZE)
fn reduce_slices(@builtin(global_invocation_id) gid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * REDUCE_WORKGROUP_SIZE;
    for (var p = gid.x; p < N_PARAMS; p += stride) {
        var g = 0.0;
        for (var i = 0u; i < rd_params.n_slices; i++) {
            g += rd_slices[i * N_PARAMS + p];
        }
        rd_d_weights[p] += g;
    }
}
