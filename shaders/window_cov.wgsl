// Covariance of every candidate window of every batch, one invocation per window.
// Exact i64 window sums from four corners; exact per-window shift by M = round(mean)
// (Qc_ab = Q_ab - M_a P_b - M_b P_a + n M_a M_b, Pc_a = P_a - n M_a, all mod 2^64 and
// exact because the true values fit in 63 bits). Where a batch's region lies at offset
// (ox, oy) inside the region the sums were built over, its X, Y are X - ox, Y - oy: the
// batch's own sums are P' = P - n o, the mean m = round(P' / n) and M = m + o, so the
// centred sums, hence every value, are those of the batch's region alone. Only then f32:
// C_ab = (Qc_ab - Pc_a Pc_b / n) / (n - 1) / (S_a S_b), regularised on the diagonal
// like SymMat::regularise. Output at out_base + index * t: the upper triangle, row by
// row, then the d feature means.

@group(0) @binding(0) var<storage, read> info: array<u32>;
@group(0) @binding(1) var<storage, read> regions: array<u32>;
@group(0) @binding(2) var<storage, read> batches: array<u32>;
@group(0) @binding(3) var<storage, read> wins: array<u32>;
@group(0) @binding(4) var<storage, read> integ: array<vec2<u32>>;
@group(0) @binding(5) var<storage, read_write> outc: array<f32>;

const REL_EPS: f32 = 1e-4;
const ABS_EPS: f32 = 1e-6;

// 1 / fixed-point scale of each catalogue feature.
fn inv_scale(code: u32) -> f32 {
    switch code {
        case 5u, 6u: { return 1.0 / 8000.0; }
        case 7u, 8u: { return 1.0 / 4000.0; }
        case 9u: { return 1.0 / 16000.0; }
        case 10u: { return 1.0 / 2097152.0; }
        default: { return 1.0; }
    }
}

var<private> c00: u32;
var<private> c10: u32;
var<private> c01: u32;
var<private> c11: u32;

fn window_sum(plane_base: u32) -> vec2<u32> {
    let s = i64_sub(integ[plane_base + c11], integ[plane_base + c10]);
    return i64_add(i64_sub(s, integ[plane_base + c01]), integ[plane_base + c00]);
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let wi = id.x + id.y * nw.x * 64u;
    if (wi >= info[3]) {
        return;
    }
    let d = info[0];
    let wb = wi * WINDOW_STRIDE;
    let x = wins[wb];
    let y = wins[wb + 1u];
    let ww = wins[wb + 2u];
    let wh = wins[wb + 3u];
    let bb = wins[wb + 4u] * BATCH_STRIDE;
    let local = wins[wb + 5u];
    let rb = batches[bb] * REGION_STRIDE;
    let ds = batches[bb + 1u];
    let t = batches[bb + 2u];
    let ob = batches[bb + 3u] + local * t;
    let w1 = regions[rb] + 1u;
    let plane = w1 * (regions[rb + 1u] + 1u);
    let ib = regions[rb + 4u];
    c00 = y * w1 + x;
    c10 = c00 + ww;
    c01 = c00 + wh * w1;
    c11 = c01 + ww;
    let n = i32(ww * wh);
    let nf = f32(n);
    let ox = i32(batches[bb + 20u]);
    let oy = i32(batches[bb + 21u]);
    var pw: array<vec2<u32>, 16>;
    var pl: array<vec2<u32>, 16>;
    var m: array<i32, 16>;
    var pc: array<f32, 16>;
    var sc: array<f32, 16>;
    for (var a = 0u; a < ds; a = a + 1u) {
        let fa = batches[bb + 4u + a];
        let code = info[META_CODES + fa];
        var off = 0;
        if (code == 3u) {
            off = ox;
        } else if (code == 4u) {
            off = oy;
        }
        let p = window_sum(ib + fa * plane);
        pw[a] = p;
        let p_own = i64_sub(p, i32_mul_wide(n, off));
        pl[a] = p_own;
        let ma = i32(round(i64_to_f32(p_own) / nf)) + off;
        m[a] = ma;
        pc[a] = i64_to_f32(i64_sub(p, i32_mul_wide(n, ma)));
        sc[a] = inv_scale(code);
    }
    var o = ob;
    for (var a = 0u; a < ds; a = a + 1u) {
        let fa = batches[bb + 4u + a];
        // sum index of (fa, fb) in the union: d + upper_index(fa, fb, d)
        let row0 = d + fa * (2u * d - fa + 1u) / 2u;
        for (var b = a; b < ds; b = b + 1u) {
            let fb = batches[bb + 4u + b];
            var q = window_sum(ib + (row0 + fb - fa) * plane);
            q = i64_sub(q, i64_mul_i32(pw[b], m[a]));
            q = i64_sub(q, i64_mul_i32(pw[a], m[b]));
            q = i64_add(q, i64_mul_i32(i32_mul_wide(m[a], m[b]), n));
            var c = (i64_to_f32(q) - pc[a] * pc[b] / nf) / (nf - 1.0) * (sc[a] * sc[b]);
            if (a == b) {
                c = c * (1.0 + REL_EPS) + ABS_EPS;
            }
            outc[o] = c;
            o = o + 1u;
        }
    }
    // then the window's feature means (feature units)
    for (var a = 0u; a < ds; a = a + 1u) {
        outc[o] = i64_to_f32(pl[a]) / nf * sc[a];
        o = o + 1u;
    }
}
