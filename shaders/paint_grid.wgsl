// The planner's cost grid painted from the segments' costs through the ground lookup
// (src/perception/ground.rs, GroundLookup::map): each cell takes the cost of the segment of
// the pixel that sees its centre; unseen cells are UNKNOWN, pixels in no segment cost
// `unclassified`. The grid holds u8 cells four to a little-endian u32 word (as the
// rollout's cell_at reads them): one invocation per word, so no two write the same word.

const NONE: u32 = 0xffffffffu;
const UNSEEN: u32 = 0xffffffffu;
const UNKNOWN: u32 = 255u;

struct PaintParams {
    words: u32,
    cells: u32,
    unclassified: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: PaintParams;
@group(0) @binding(1) var<storage, read> lookup: array<u32>;     // pixel per cell, or UNSEEN
@group(0) @binding(2) var<storage, read> ids: array<u32>;        // segment per pixel, or NONE
@group(0) @binding(3) var<storage, read> seg_cost: array<u32>;
@group(0) @binding(4) var<storage, read_write> grid: array<u32>;

@compute @workgroup_size(64)
fn paint_grid(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w = gid.x;
    if (w >= p.words) {
        return;
    }
    var word = 0u;
    for (var b = 0u; b < 4u; b++) {
        let c = 4u * w + b;
        if (c >= p.cells) {
            break;
        }
        var cost = UNKNOWN;
        let px = lookup[c];
        if (px != UNSEEN) {
            let s = ids[px];
            if (s == NONE) {
                cost = p.unclassified;
            } else {
                cost = seg_cost[s];
            }
        }
        word = word | ((cost & 0xffu) << (8u * b));
    }
    grid[w] = word;
}
