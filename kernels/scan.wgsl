// Exclusive prefix sum of u32 (for sample compaction: a sample's slot in the
// compacted array is the number of surviving samples before it).
//
// Three-phase scan (Blelloch's "scan then propagate", with a Hillis-Steele
// scan inside each block):
//   1. scan_blocks: each workgroup scans WORKGROUP_SIZE elements in workgroup
//      memory and writes its block total to block_sums[block];
//   2. the host scans block_sums the same way (recursively, until one block);
//   3. add_block_offsets: every element adds its block's exclusive offset.
// Integer addition is exact, so every backend must agree bit for bit.
//
// Blocks are numbered over a 2-D grid (x + y * groups.x) so more than 65535
// blocks fit in one dispatch.

override WORKGROUP_SIZE: u32 = 256u;

struct ScanParams {
    n: u32,
}

@group(0) @binding(0) var<storage, read> scan_in: array<u32>;
@group(0) @binding(1) var<storage, read_write> scan_out: array<u32>;
@group(0) @binding(2) var<storage, read_write> block_sums: array<u32>;
@group(0) @binding(3) var<uniform> scan_params: ScanParams;

var<workgroup> tile: array<u32, WORKGROUP_SIZE>;

fn block_index(wg: vec3<u32>, groups: vec3<u32>) -> u32 {
    return wg.x + wg.y * groups.x;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn scan_blocks(@builtin(workgroup_id) wg: vec3<u32>,
               @builtin(num_workgroups) groups: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let block = block_index(wg, groups);
    let i = block * WORKGROUP_SIZE + lid;
    var value = 0u;
    if (i < scan_params.n) {
        value = scan_in[i];
    }
    tile[lid] = value;
    workgroupBarrier();
    // Hillis-Steele: after the step with offset d, tile[k] holds the sum of
    // the 2d elements ending at k.
    for (var offset = 1u; offset < WORKGROUP_SIZE; offset *= 2u) {
        var left = 0u;
        if (lid >= offset) {
            left = tile[lid - offset];
        }
        workgroupBarrier();
        tile[lid] += left;
        workgroupBarrier();
    }
    if (i < scan_params.n) {
        scan_out[i] = tile[lid] - value; // inclusive -> exclusive
    }
    // A 2-D grid may have more workgroups than blocks: only real blocks
    // (at least one, for n = 0) have a total.
    if (lid == WORKGROUP_SIZE - 1u && block * WORKGROUP_SIZE < max(scan_params.n, 1u)) {
        block_sums[block] = tile[lid];
    }
}

struct OffsetParams {
    n: u32,
}

@group(0) @binding(0) var<storage, read_write> offset_data: array<u32>;
@group(0) @binding(1) var<storage, read> block_offsets: array<u32>;
@group(0) @binding(2) var<uniform> offset_params: OffsetParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn add_block_offsets(@builtin(workgroup_id) wg: vec3<u32>,
                     @builtin(num_workgroups) groups: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let block = block_index(wg, groups);
    let i = block * WORKGROUP_SIZE + lid;
    if (i < offset_params.n) {
        offset_data[i] += block_offsets[block];
    }
}
