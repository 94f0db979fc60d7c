// Feature images of every region, as exact fixed-point integers (see src/gpu/mod.rs;
// codes F_* and scales SCALE_* come from the catalogue prelude): R, G, B, X, Y as they
// are; I1000 = 299 R + 587 G + 114 B (= 1000 I, exact); Ix, Iy = Sobel of I1000
// (= SCALE_IX Ix); Ixx, Iyy = second-order Sobel of I1000 (= SCALE_IXX Ixx);
// Mag = round(SCALE_MAG / SCALE_IX sqrt(Ix'^2 + Iy'^2)); Dir = round(SCALE_DIR
// atan2(|Iy|, |Ix|)). The input holds each region with a one-pixel border, already
// clamped to the frame on upload. Output plane k of region r: feat_base + k*w*h + y*w + x.
// CPU twin: gpu::twin::features.

@group(0) @binding(0) var<storage, read> info: Info;
@group(0) @binding(1) var<storage, read> regions: array<Region>;
@group(0) @binding(2) var<storage, read> rgb: array<u32>;
@group(0) @binding(3) var<storage, read_write> feats: array<i32>;

fn inten(base: u32, stride: u32, x: u32, y: u32) -> i32 {
    let p = rgb[base + y * stride + x];
    let r = i32(p & 0xffu);
    let g = i32((p >> 8u) & 0xffu);
    let b = i32((p >> 16u) & 0xffu);
    return 299 * r + 587 * g + 114 * b;
}

@compute @workgroup_size(WG_2D, WG_2D, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let r = id.z;
    let w = regions[r].w;
    let h = regions[r].h;
    let x = id.x;
    let y = id.y;
    if (x >= w || y >= h) {
        return;
    }
    let in_base = regions[r].in_base;
    let feat_base = regions[r].feat_base;
    let st = w + 2u;
    // 3x3 neighbourhood in the bordered input, centre at (x+1, y+1)
    let a = inten(in_base, st, x, y);
    let b = inten(in_base, st, x + 1u, y);
    let c = inten(in_base, st, x + 2u, y);
    let d_ = inten(in_base, st, x, y + 1u);
    let e = inten(in_base, st, x + 1u, y + 1u);
    let f = inten(in_base, st, x + 2u, y + 1u);
    let g = inten(in_base, st, x, y + 2u);
    let h_ = inten(in_base, st, x + 1u, y + 2u);
    let i = inten(in_base, st, x + 2u, y + 2u);
    let ix = (c + 2 * f + i) - (a + 2 * d_ + g);
    let iy = (g + 2 * h_ + i) - (a + 2 * b + c);
    let ixx = (a - 2 * b + c) + 2 * (d_ - 2 * e + f) + (g - 2 * h_ + i);
    let iyy = (a - 2 * d_ + g) + 2 * (b - 2 * e + h_) + (c - 2 * f + i);
    let p = rgb[in_base + (y + 1u) * st + x + 1u];
    let d = info.d;
    let plane = w * h;
    let o = feat_base + y * w + x;
    for (var k = 0u; k < d; k = k + 1u) {
        let code = info.codes[k];
        var v: i32 = 0;
        switch code {
            case F_R: { v = i32(p & 0xffu); }
            case F_G: { v = i32((p >> 8u) & 0xffu); }
            case F_B: { v = i32((p >> 16u) & 0xffu); }
            case F_X: { v = i32(x); }
            case F_Y: { v = i32(y); }
            case F_IX: { v = ix; }
            case F_IY: { v = iy; }
            case F_IXX: { v = ixx; }
            case F_IYY: { v = iyy; }
            case F_MAG: {
                let fx = f32(ix);
                let fy = f32(iy);
                v = i32(round((SCALE_MAG / SCALE_IX) * sqrt(fx * fx + fy * fy)));
            }
            case F_DIR: {
                if (ix == 0 && iy == 0) {
                    v = 0;
                } else {
                    v = i32(round(SCALE_DIR * atan2(f32(abs(iy)), f32(abs(ix)))));
                }
            }
            default: { v = 0; }
        }
        feats[o + k * plane] = v;
    }
}
