// Library (no entry point), part of every kernel's prelude (src/gpu/prelude.rs):
// signed 64-bit integers emulated as vec2<u32>(lo, hi), two's complement, wrapping
// (mod 2^64) like the u32/i32 arithmetic of WGSL. Wrapping is what makes the
// integral tensors exact: any difference of corner sums that fits in 63 bits comes out
// exact even when the corner sums themselves wrapped.

fn i64_from_i32(v: i32) -> vec2<u32> {
    return vec2<u32>(bitcast<u32>(v), select(0u, 0xffffffffu, v < 0));
}

fn i64_add(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let lo = a.x + b.x;
    return vec2<u32>(lo, a.y + b.y + select(0u, 1u, lo < a.x));
}

fn i64_sub(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    return vec2<u32>(a.x - b.x, a.y - b.y - select(0u, 1u, a.x < b.x));
}

// Full 64-bit product of two u32.
fn u32_mul_wide(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let lo = (p00 & 0xffffu) | (mid << 16u);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(lo, hi);
}

// Exact 64-bit product of two i32.
fn i32_mul_wide(a: i32, b: i32) -> vec2<u32> {
    let ua = bitcast<u32>(a);
    let ub = bitcast<u32>(b);
    let p = u32_mul_wide(ua, ub);
    var hi = p.y;
    if (a < 0) {
        hi = hi - ub;
    }
    if (b < 0) {
        hi = hi - ua;
    }
    return vec2<u32>(p.x, hi);
}

// a * m mod 2^64 (a: i64, m: i32).
fn i64_mul_i32(a: vec2<u32>, m: i32) -> vec2<u32> {
    let um = bitcast<u32>(m);
    let p = u32_mul_wide(a.x, um);
    var hi = p.y + a.y * um;
    if (m < 0) {
        hi = hi - a.x;
    }
    return vec2<u32>(p.x, hi);
}

fn i64_neg(a: vec2<u32>) -> vec2<u32> {
    return i64_sub(vec2<u32>(0u, 0u), a);
}

// Nearest f32 of an i64 (two roundings, relative error < 2^-23). Negative values are
// negated first: hi * 2^32 + lo with hi = -1 and a large lo would cancel.
fn i64_to_f32(a: vec2<u32>) -> f32 {
    if (bitcast<i32>(a.y) < 0) {
        let n = i64_neg(a);
        return -(f32(n.y) * 4294967296.0 + f32(n.x));
    }
    return f32(a.y) * 4294967296.0 + f32(a.x);
}
