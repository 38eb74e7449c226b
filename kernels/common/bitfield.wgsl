// common/bitfield: where the occupancy bitfield keeps its cells and their
// max-pooled mip levels (occupancy.wgsl builds them, ray_march.wgsl reads
// them; the oracle's `yamata_reference::ray_march::mip_first_word`).
//
// Words 0 .. ceil(K res^3 / 32): one bit per cell of the K cascades (cell
// k res^3 + x + res (y + res z)). Then, for m = 1, 2, ... in turn, mip level
// m: cascade k's cells at side S_m = res >> m, bit k S_m^3 + x + S_m (y +
// S_m z) set iff any of the 8 cells of level m - 1 it covers is, i.e. any
// of the 2^m x 2^m x 2^m cells. A level starts on a whole word, so each is
// written by its own words.

fn mip_words(m: u32, res: u32, cascades: u32) -> u32 {
    let side = res >> m;
    return (max(cascades, 1u) * side * side * side + 31u) / 32u;
}

// First word of mip level m (m = 0: the cells themselves, word 0).
fn mip_first_word(m: u32, res: u32, cascades: u32) -> u32 {
    var first = 0u;
    for (var j = 0u; j < m; j++) {
        first += mip_words(j, res, cascades);
    }
    return first;
}
