// Covariance of every candidate window of every batch, one invocation per window.
// Exact i64 window sums from four corners; exact per-window shift by M = round(mean)
// (Qc_ab = Q_ab - M_a P_b - M_b P_a + n M_a M_b, Pc_a = P_a - n M_a, all mod 2^64 and
// exact because the true values fit in 63 bits). Where a batch's region lies at offset
// (ox, oy) inside the region the sums were built over, its X, Y are X - ox, Y - oy: the
// batch's own sums are P' = P - n o, the mean m = round(P' / n) and M = m + o, so the
// centred sums, hence every value, are those of the batch's region alone. Only then f32:
// C_ab = (Qc_ab - Pc_a Pc_b / n) / (n - 1) / (S_a S_b), regularised on the diagonal
// like SymMat::regularise. Output at out_base + index * t: the upper triangle, row by
// row, then the d feature means. CPU twin: gpu::twin::window_cov.

@group(0) @binding(0) var<storage, read> info: Info;
@group(0) @binding(1) var<storage, read> regions: array<Region>;
@group(0) @binding(2) var<storage, read> batches: array<Batch>;
@group(0) @binding(3) var<storage, read> wins: array<Window>;
@group(0) @binding(4) var<storage, read> integ: array<vec2<u32>>;
@group(0) @binding(5) var<storage, read_write> outc: array<f32>;

const REL_EPS: f32 = 1e-4;
const ABS_EPS: f32 = 1e-6;

var<private> c00: u32;
var<private> c10: u32;
var<private> c01: u32;
var<private> c11: u32;

fn window_sum(plane_base: u32) -> vec2<u32> {
    let s = i64_sub(integ[plane_base + c11], integ[plane_base + c10]);
    return i64_add(i64_sub(s, integ[plane_base + c01]), integ[plane_base + c00]);
}

@compute @workgroup_size(WG_1D, 1, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let wi = id.x + id.y * nw.x * WG_1D;
    if (wi >= info.windows) {
        return;
    }
    let d = info.d;
    let x = wins[wi].x;
    let y = wins[wi].y;
    let ww = wins[wi].w;
    let wh = wins[wi].h;
    let bi = wins[wi].batch;
    let local = wins[wi].local;
    let r = batches[bi].region;
    let ds = batches[bi].d_sub;
    let t = batches[bi].t_sub;
    let ob = batches[bi].out_base + local * t;
    let w1 = regions[r].w + 1u;
    let plane = w1 * (regions[r].h + 1u);
    let ib = regions[r].integ_base;
    c00 = y * w1 + x;
    c10 = c00 + ww;
    c01 = c00 + wh * w1;
    c11 = c01 + ww;
    let n = i32(ww * wh);
    let nf = f32(n);
    let ox = i32(batches[bi].ox);
    let oy = i32(batches[bi].oy);
    var pw: array<vec2<u32>, MAX_FEATURES>;
    var pl: array<vec2<u32>, MAX_FEATURES>;
    var m: array<i32, MAX_FEATURES>;
    var pc: array<f32, MAX_FEATURES>;
    var sc: array<f32, MAX_FEATURES>;
    for (var a = 0u; a < ds; a = a + 1u) {
        let fa = batches[bi].idx[a];
        let code = info.codes[fa];
        var off = 0;
        if (code == F_X) {
            off = ox;
        } else if (code == F_Y) {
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
        let fa = batches[bi].idx[a];
        // sum index of (fa, fb) in the union: d + upper_index(fa, fb, d)
        let row0 = d + fa * (2u * d - fa + 1u) / 2u;
        for (var b = a; b < ds; b = b + 1u) {
            let fb = batches[bi].idx[b];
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
