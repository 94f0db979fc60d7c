//! The one assembly of a kernel's WGSL source, shared by `build.rs` (which includes this
//! file with `#[path]`, so it imports nothing from the crate) and the run-time context:
//! the catalogue constants, `shaders/layout.wgsl` (the records), `shaders/lib_i64.wgsl`
//! (64-bit integer helpers), then the kernel. Run time passes the catalogue rendered
//! from `src/features.rs` (`layout::render_catalogue`); the build passes
//! [`CATALOGUE`], the same text checked in (a test keeps the two equal).

/// `shaders/catalogue.wgsl`: the checked-in rendering of the feature catalogue.
pub const CATALOGUE: &str = include_str!("../../shaders/catalogue.wgsl");
/// `shaders/layout.wgsl`: the records shared with `src/gpu/layout.rs`.
pub const LAYOUT: &str = include_str!("../../shaders/layout.wgsl");
/// `shaders/lib_i64.wgsl`: emulated 64-bit integers.
pub const LIB_I64: &str = include_str!("../../shaders/lib_i64.wgsl");

/// The prelude's files, in assembly order (the first is the catalogue's place).
pub const PRELUDE_FILES: [&str; 3] = ["catalogue.wgsl", "layout.wgsl", "lib_i64.wgsl"];

/// The kernels, in pipeline order: (file name, source).
pub const KERNELS: [(&str, &str); 4] = [
    ("features.wgsl", include_str!("../../shaders/features.wgsl")),
    ("scan_cols.wgsl", include_str!("../../shaders/scan_cols.wgsl")),
    ("scan_rows.wgsl", include_str!("../../shaders/scan_rows.wgsl")),
    ("window_cov.wgsl", include_str!("../../shaders/window_cov.wgsl")),
];

/// One kernel's full source and where each of its parts came from.
pub struct Assembled {
    pub source: String,
    /// (file name, lines) of each part, in order
    pub parts: Vec<(String, usize)>,
}

impl Assembled {
    /// The file and line (1-based) of line `line` of [`Assembled::source`].
    pub fn locate(&self, line: usize) -> (String, usize) {
        let mut l = line;
        for (f, n) in &self.parts {
            if l <= *n {
                return (f.clone(), l);
            }
            l -= n;
        }
        (self.parts.last().map_or(String::new(), |p| p.0.clone()), l)
    }
}

/// The source of kernel `name` (`kernel`) with the prelude built on `catalogue`.
pub fn assemble(catalogue: &str, name: &str, kernel: &str) -> Assembled {
    let mut source = String::new();
    let mut parts = Vec::new();
    for (file, text) in PRELUDE_FILES.iter().zip([catalogue, LAYOUT, LIB_I64]).chain([(&name, kernel)]) {
        let start = source.len();
        source.push_str(text);
        if !source.ends_with('\n') {
            source.push('\n');
        }
        parts.push((format!("shaders/{file}"), source[start..].lines().count()));
    }
    Assembled { source, parts }
}
