// Column prefix sums: integral plane k of a region gets, at (y+1, x+1), the sum over
// rows 0..=y of column x of sum term k (P_i = q_i, or Q_ij = q_i q_j as an exact i64).
// Row 0 and column 0 are zero. One invocation per (integral column, term, region);
// neighbouring invocations touch neighbouring columns, so every row step is coalesced.
// No barriers (lavapipe is slow with them). CPU twin: gpu::twin::scan_cols.

@group(0) @binding(0) var<storage, read> info: Info;
@group(0) @binding(1) var<storage, read> regions: array<Region>;
@group(0) @binding(2) var<storage, read> feats: array<i32>;
@group(0) @binding(3) var<storage, read_write> integ: array<vec2<u32>>;

@compute @workgroup_size(WG_1D, 1, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let r = id.z;
    let w = regions[r].w;
    let h = regions[r].h;
    let cx = id.x;
    let k = id.y;
    if (cx > w || k >= info.s) {
        return;
    }
    let w1 = w + 1u;
    let base = regions[r].integ_base + k * w1 * (h + 1u);
    integ[base + cx] = vec2<u32>(0u, 0u);
    if (cx == 0u) {
        for (var y = 1u; y <= h; y = y + 1u) {
            integ[base + y * w1] = vec2<u32>(0u, 0u);
        }
        return;
    }
    let fi = info.terms[k].i;
    let fj = info.terms[k].j;
    let plane = w * h;
    let fb = regions[r].feat_base + cx - 1u;
    let pi = fb + fi * plane;
    var acc = vec2<u32>(0u, 0u);
    if (fj == NO_FEATURE) {
        for (var y = 0u; y < h; y = y + 1u) {
            acc = i64_add(acc, i64_from_i32(feats[pi + y * w]));
            integ[base + (y + 1u) * w1 + cx] = acc;
        }
    } else {
        let pj = fb + fj * plane;
        for (var y = 0u; y < h; y = y + 1u) {
            acc = i64_add(acc, i32_mul_wide(feats[pi + y * w], feats[pj + y * w]));
            integ[base + (y + 1u) * w1 + cx] = acc;
        }
    }
}
