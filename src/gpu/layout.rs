//! The host/device contract of the GPU engine, in one place: the records the CPU uploads
//! (`#[repr(C)]`, [`bytemuck::Pod`]), mirrored field by field by `shaders/layout.wgsl`
//! (a test reflects that file with naga and compares every size and offset with these
//! structs), the fixed-point scale of each feature, and the WGSL constants rendered
//! from the feature catalogue (`shaders/catalogue.wgsl`, which build-time validation
//! uses, is this rendering checked in; a test fails when the two differ).
//!
//! Every buffer is an array of one record type, except `info`: one [`InfoHeader`]
//! followed by `s` [`Term`]s (WGSL: `struct Info { ..., terms: array<Term> }`).

use crate::features::{Feature, COLOUR_FEATURES};
use bytemuck::{Pod, Zeroable};

/// Most features of one descriptor on the GPU (the records' fixed arrays; WGSL
/// `MAX_FEATURES`). The GPU computes the colour features of the catalogue only: a
/// descriptor with depth features is refused by name (`gpu::plan`), so this bound
/// stays below the CPU's (`features::MAX_FEATURES`).
pub const MAX_FEATURES: usize = 16;

/// The features the GPU kernels compute: the colour part of the catalogue.
pub fn gpu_features() -> &'static [Feature] {
    &Feature::ALL[..COLOUR_FEATURES]
}

/// `Term::j` of a first-order sum (`P_i`, no second feature).
pub const NO_FEATURE: u32 = u32::MAX;
/// Workgroup size of the one-dimensional kernels (scans, windows); WGSL `WG_1D`.
pub const WG_1D: u32 = 64;
/// Workgroup side of the per-pixel feature kernel (`WG_2D` x `WG_2D`); WGSL `WG_2D`.
pub const WG_2D: u32 = 16;

/// Head of the `info` buffer: sizes of the call and the union feature set's codes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct InfoHeader {
    /// union features
    pub d: u32,
    /// sums per integral corner, `d + d(d+1)/2`
    pub s: u32,
    /// regions the sums are built over
    pub regions: u32,
    /// windows of every batch
    pub windows: u32,
    /// catalogue code ([`Feature::index`]) of each union feature
    pub codes: [u32; MAX_FEATURES],
}

/// One sum of an integral corner: `P_i` (`j` = [`NO_FEATURE`]) or `Q_ij` (`i <= j`),
/// indices into the union feature set. Sum `k` is `info.terms[k]`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Term {
    pub i: u32,
    pub j: u32,
}

/// A region the sums are built over; bases are word offsets into the shared buffers.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct RegionRec {
    pub w: u32,
    pub h: u32,
    /// first word of the region's bordered RGB input (`(w+2)(h+2)` words)
    pub in_base: u32,
    /// first word of its feature images (`d` planes of `w h`)
    pub feat_base: u32,
    /// first i64 of its integral tensors (`s` planes of `(w+1)(h+1)`)
    pub integ_base: u32,
    pub pad: [u32; 3],
}

/// One batch of windows: a sub-descriptor of the union over one region.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct BatchRec {
    /// index of the region record the sums are built over
    pub region: u32,
    /// features of the sub-descriptor
    pub d_sub: u32,
    /// output values per window ([`out_stride`] of `d_sub`)
    pub t_sub: u32,
    /// first output value of the batch
    pub out_base: u32,
    /// union index of each sub-descriptor feature
    pub idx: [u32; MAX_FEATURES],
    /// offset of the batch's own region inside the region the sums are built over
    pub ox: u32,
    pub oy: u32,
    pub pad: [u32; 2],
}

/// One candidate window, in the coordinates of the region the sums are built over.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct WindowRec {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
    /// batch index
    pub batch: u32,
    /// index of the window inside its batch
    pub local: u32,
    pub pad: [u32; 2],
}

/// Output values per window: the packed covariance's upper triangle, then the `d` means.
pub fn out_stride(d: usize) -> usize {
    d * (d + 1) / 2 + d
}

/// Fixed-point scale `S` of a feature on the GPU (`q = S f`). The integer features are
/// exact at these scales: `1000 I = 299 R + 587 G + 114 B`, Sobel of it is `8000 Ix`,
/// the second-order Sobel `4000 Ixx`; Mag and Dir are rounded at `S`.
pub fn feature_scale(f: Feature) -> f64 {
    match f {
        Feature::R | Feature::G | Feature::B | Feature::X | Feature::Y => 1.0,
        Feature::Ix | Feature::Iy => 8000.0,
        Feature::Ixx | Feature::Iyy => 4000.0,
        Feature::Mag => 16000.0,
        Feature::Dir => 2097152.0,
        // not computed on the GPU: descriptors with them are refused (`gpu::plan`)
        Feature::Z
        | Feature::Zx
        | Feature::Zy
        | Feature::Zxx
        | Feature::Zyy
        | Feature::GradZ
        | Feature::Xw
        | Feature::Yw
        | Feature::Zw
        | Feature::Nx
        | Feature::Ny
        | Feature::Valid => 1.0,
    }
}

/// WGSL name of a feature's code constant (`F_` and the upper-case catalogue name).
fn code_name(f: Feature) -> String {
    format!("F_{}", f.name().to_uppercase())
}

/// The WGSL constants of the feature catalogue: `MAX_FEATURES`, each feature's code
/// (`F_R = 0u`, ...) and fixed-point scale (`SCALE_R`, ...), and `inv_scale(code)`.
/// The first part of every kernel's prelude at run time; `shaders/catalogue.wgsl` holds
/// the same text for build-time validation (checked by a test).
pub fn render_catalogue() -> String {
    let mut s = String::from(
        "// GENERATED from the feature catalogue (src/features.rs) and the fixed-point scales\n\
         // (src/gpu/layout.rs) by `gpu::layout::render_catalogue`; do not edit. To update:\n\
         // UPDATE_CATALOGUE=1 cargo test --lib gpu::layout\n\n",
    );
    s.push_str(&format!("const MAX_FEATURES: u32 = {MAX_FEATURES}u;\n"));
    s.push_str(&format!("const CATALOGUE_LEN: u32 = {}u;\n", gpu_features().len()));
    for &f in gpu_features() {
        s.push_str(&format!("const {}: u32 = {}u;\n", code_name(f), f.index()));
    }
    for &f in gpu_features() {
        s.push_str(&format!("const SCALE_{}: f32 = {:?};\n", f.name().to_uppercase(), feature_scale(f)));
    }
    // 1 / S by code; scale-1 features fall to the default
    s.push_str(
        "\n// 1 / fixed-point scale of a catalogue feature.\nfn inv_scale(code: u32) -> f32 {\n    switch code {\n",
    );
    let mut scales: Vec<f64> = Vec::new();
    for &f in gpu_features() {
        let sc = feature_scale(f);
        if sc != 1.0 && !scales.contains(&sc) {
            scales.push(sc);
        }
    }
    for sc in scales {
        let codes: Vec<String> =
            gpu_features().iter().filter(|&&f| feature_scale(f) == sc).map(|&f| code_name(f)).collect();
        s.push_str(&format!("        case {}: {{ return 1.0 / {sc:?}; }}\n", codes.join(", ")));
    }
    s.push_str("        default: { return 1.0; }\n    }\n}\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// A record as the test sees it: (WGSL struct, its size, [(member, offset)]).
    type Record = (&'static str, usize, Vec<(&'static str, usize)>);

    fn records() -> Vec<Record> {
        macro_rules! rec {
            ($wgsl:literal, $t:ty, [$($f:ident),*]) => {
                ($wgsl, size_of::<$t>(), vec![$((stringify!($f), offset_of!($t, $f))),*])
            };
        }
        vec![
            rec!("Term", Term, [i, j]),
            rec!("Region", RegionRec, [w, h, in_base, feat_base, integ_base, pad]),
            rec!("Batch", BatchRec, [region, d_sub, t_sub, out_base, idx, ox, oy, pad]),
            rec!("Window", WindowRec, [x, y, w, h, batch, local, pad]),
        ]
    }

    fn layout_module() -> naga::Module {
        let src = format!("{}{}", render_catalogue(), super::super::prelude::LAYOUT);
        naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(&src)))
    }

    fn wgsl_struct<'a>(m: &'a naga::Module, name: &str) -> (&'a [naga::StructMember], u32) {
        m.types
            .iter()
            .find_map(|(_, t)| match (&t.name, &t.inner) {
                (Some(n), naga::TypeInner::Struct { members, span }) if n == name => Some((&members[..], *span)),
                _ => None,
            })
            .unwrap_or_else(|| panic!("shaders/layout.wgsl has no struct {name}"))
    }

    #[test]
    fn wgsl_records_match_the_rust_records() {
        let m = layout_module();
        for (name, size, fields) in records() {
            let (members, span) = wgsl_struct(&m, name);
            assert_eq!(span as usize, size, "struct {name}: WGSL size {span}, Rust size {size}");
            let wgsl: Vec<(&str, usize)> =
                members.iter().map(|mb| (mb.name.as_deref().unwrap_or("?"), mb.offset as usize)).collect();
            assert_eq!(wgsl, fields, "struct {name}: WGSL members (name, offset) against Rust");
        }
        // Info: the header's fields, then the terms right after it
        let (members, _) = wgsl_struct(&m, "Info");
        let mut want = vec![
            ("d", offset_of!(InfoHeader, d)),
            ("s", offset_of!(InfoHeader, s)),
            ("regions", offset_of!(InfoHeader, regions)),
            ("windows", offset_of!(InfoHeader, windows)),
            ("codes", offset_of!(InfoHeader, codes)),
        ];
        want.push(("terms", size_of::<InfoHeader>()));
        let got: Vec<(&str, usize)> =
            members.iter().map(|mb| (mb.name.as_deref().unwrap_or("?"), mb.offset as usize)).collect();
        assert_eq!(got, want, "struct Info");
        // array strides: each record array is packed at the Rust size
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(m.to_ctx()).unwrap();
        for (h, t) in m.types.iter() {
            if let naga::TypeInner::Array { base, stride, .. } = t.inner {
                assert_eq!(stride, layouter[base].size, "array of {:?}: stride", m.types[base].name);
            }
            let _ = h;
        }
    }

    #[test]
    fn wgsl_constants_match_the_rust_constants() {
        let m = layout_module();
        let value = |name: &str| -> u32 {
            let (_, c) = m
                .constants
                .iter()
                .find(|(_, c)| c.name.as_deref() == Some(name))
                .unwrap_or_else(|| panic!("no const {name}"));
            match m.global_expressions[c.init] {
                naga::Expression::Literal(naga::Literal::U32(v)) => v,
                ref e => panic!("const {name}: {e:?}"),
            }
        };
        assert_eq!(value("NO_FEATURE"), NO_FEATURE);
        assert_eq!(value("WG_1D"), WG_1D);
        assert_eq!(value("WG_2D"), WG_2D);
        assert_eq!(value("MAX_FEATURES") as usize, MAX_FEATURES);
        for &f in gpu_features() {
            assert_eq!(value(&code_name(f)) as usize, f.index(), "{}", f.name());
        }
    }

    /// Build-time validation compiles the kernels with `shaders/catalogue.wgsl`, run time
    /// with [`render_catalogue`]: they must be the same text.
    #[test]
    fn checked_in_catalogue_is_the_rendering() {
        let fresh = render_catalogue();
        if std::env::var_os("UPDATE_CATALOGUE").is_some() {
            let p = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/catalogue.wgsl");
            std::fs::write(p, &fresh).unwrap();
        }
        assert_eq!(
            super::super::prelude::CATALOGUE,
            fresh,
            "shaders/catalogue.wgsl differs from the catalogue's rendering; run UPDATE_CATALOGUE=1 cargo test --lib gpu::layout"
        );
    }

    #[test]
    fn records_are_whole_words() {
        assert_eq!(size_of::<InfoHeader>(), 4 * (4 + MAX_FEATURES));
        assert_eq!(size_of::<Term>(), 8);
        assert_eq!(size_of::<RegionRec>(), 32);
        assert_eq!(size_of::<BatchRec>(), 4 * (6 + MAX_FEATURES + 2));
        assert_eq!(size_of::<WindowRec>(), 32);
    }
}
