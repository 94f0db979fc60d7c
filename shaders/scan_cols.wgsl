// Column prefix sums: integral plane k of a region gets, at (y+1, x+1), the sum over
// rows 0..=y of column x of sum term k (P_i = q_i, or Q_ij = q_i q_j as an exact i64).
// Row 0 and column 0 are zero. One invocation per (integral column, term, region);
// neighbouring invocations touch neighbouring columns, so every row step is coalesced.
// No barriers (lavapipe is slow with them).

@group(0) @binding(0) var<storage, read> info: array<u32>;
@group(0) @binding(1) var<storage, read> regions: array<u32>;
@group(0) @binding(2) var<storage, read> feats: array<i32>;
@group(0) @binding(3) var<storage, read_write> integ: array<vec2<u32>>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let rb = id.z * REGION_STRIDE;
    let w = regions[rb];
    let h = regions[rb + 1u];
    let cx = id.x;
    let k = id.y;
    if (cx > w || k >= info[1]) {
        return;
    }
    let w1 = w + 1u;
    let base = regions[rb + 4u] + k * w1 * (h + 1u);
    integ[base + cx] = vec2<u32>(0u, 0u);
    if (cx == 0u) {
        for (var y = 1u; y <= h; y = y + 1u) {
            integ[base + y * w1] = vec2<u32>(0u, 0u);
        }
        return;
    }
    let fi = info[META_TERMS + 2u * k];
    let fj = info[META_TERMS + 2u * k + 1u];
    let plane = w * h;
    let fb = regions[rb + 3u] + cx - 1u;
    let pi = fb + fi * plane;
    var acc = vec2<u32>(0u, 0u);
    if (fj == 0xffffffffu) {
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
