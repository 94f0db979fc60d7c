// GENERATED from the feature catalogue (src/features.rs) and the fixed-point scales
// (src/gpu/layout.rs) by `gpu::layout::render_catalogue`; do not edit. To update:
// UPDATE_CATALOGUE=1 cargo test --lib gpu::layout

const MAX_FEATURES: u32 = 16u;
const CATALOGUE_LEN: u32 = 11u;
const F_R: u32 = 0u;
const F_G: u32 = 1u;
const F_B: u32 = 2u;
const F_X: u32 = 3u;
const F_Y: u32 = 4u;
const F_IX: u32 = 5u;
const F_IY: u32 = 6u;
const F_IXX: u32 = 7u;
const F_IYY: u32 = 8u;
const F_MAG: u32 = 9u;
const F_DIR: u32 = 10u;
const SCALE_R: f32 = 1.0;
const SCALE_G: f32 = 1.0;
const SCALE_B: f32 = 1.0;
const SCALE_X: f32 = 1.0;
const SCALE_Y: f32 = 1.0;
const SCALE_IX: f32 = 8000.0;
const SCALE_IY: f32 = 8000.0;
const SCALE_IXX: f32 = 4000.0;
const SCALE_IYY: f32 = 4000.0;
const SCALE_MAG: f32 = 16000.0;
const SCALE_DIR: f32 = 2097152.0;

// 1 / fixed-point scale of a catalogue feature.
fn inv_scale(code: u32) -> f32 {
    switch code {
        case F_IX, F_IY: { return 1.0 / 8000.0; }
        case F_IXX, F_IYY: { return 1.0 / 4000.0; }
        case F_MAG: { return 1.0 / 16000.0; }
        case F_DIR: { return 1.0 / 2097152.0; }
        default: { return 1.0; }
    }
}
