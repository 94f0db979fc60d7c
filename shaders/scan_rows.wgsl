// Row prefix sums, in place, over the column sums written by scan_cols.wgsl: after it,
// integral plane k holds at (y, x) the exact i64 sum of term k over rows < y, columns
// < x. One invocation per (row, term, region), no barriers. CPU twin:
// gpu::twin::scan_rows.

@group(0) @binding(0) var<storage, read> info: Info;
@group(0) @binding(1) var<storage, read> regions: array<Region>;
@group(0) @binding(2) var<storage, read_write> integ: array<vec2<u32>>;

@compute @workgroup_size(WG_1D, 1, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let r = id.z;
    let w = regions[r].w;
    let h = regions[r].h;
    let y = id.x + 1u;
    let k = id.y;
    if (y > h || k >= info.s) {
        return;
    }
    let w1 = w + 1u;
    let row = regions[r].integ_base + k * w1 * (h + 1u) + y * w1;
    var acc = vec2<u32>(0u, 0u);
    for (var x = 1u; x <= w; x = x + 1u) {
        acc = i64_add(acc, integ[row + x]);
        integ[row + x] = acc;
    }
}
