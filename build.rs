//! Build script: validates every WGSL kernel with naga (the same front end wgpu uses),
//! so a shader error fails the build naming the file and line. Each kernel is assembled
//! by `src/gpu/prelude.rs`, the same code the run-time context uses, with the checked-in
//! catalogue constants (`shaders/catalogue.wgsl`, kept equal to the run-time rendering
//! by a test). A `.wgsl` file in `shaders/` that is neither prelude nor kernel is an
//! error, so a new kernel cannot be left out of the list.

#[allow(dead_code)] // the run-time half of the module is not used here
#[path = "src/gpu/prelude.rs"]
mod prelude;

use std::fs;
use std::path::Path;

fn main() {
    println!("cargo:rerun-if-changed=shaders");
    println!("cargo:rerun-if-changed=src/gpu/prelude.rs");
    let mut errors = Vec::new();
    if let Ok(rd) = fs::read_dir(Path::new("shaders")) {
        for p in rd.filter_map(|e| e.ok().map(|e| e.path())) {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
            println!("cargo:rerun-if-changed={}", p.display());
            if name.ends_with(".wgsl")
                && !prelude::PRELUDE_FILES.contains(&name.as_str())
                && !prelude::KERNELS.iter().any(|(k, _)| *k == name)
            {
                errors.push(format!("shaders/{name}: neither a prelude file nor a kernel of src/gpu/prelude.rs"));
            }
        }
    }
    for (name, src) in prelude::KERNELS {
        let a = prelude::assemble(prelude::CATALOGUE, name, src);
        let full = &a.source;
        let here = |loc: Option<naga::SourceLocation>| match loc {
            Some(l) => a.locate(l.line_number as usize),
            None => (format!("shaders/{name}"), 0),
        };
        let module = match naga::front::wgsl::parse_str(full) {
            Ok(m) => m,
            Err(e) => {
                let (f, l) = here(e.location(full));
                errors.push(format!("{f}:{l}: WGSL parse error: {}", e.emit_to_string(full)));
                continue;
            }
        };
        let mut v =
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty());
        if let Err(e) = v.validate(&module) {
            let (f, l) = here(e.location(full));
            errors.push(format!("{f}:{l}: WGSL validation error: {}", e.emit_to_string(full)));
            continue;
        }
        if !module.entry_points.iter().any(|ep| ep.name == "main") {
            errors.push(format!("shaders/{name}: kernel has no `main` entry point"));
        }
    }
    if !errors.is_empty() {
        for e in &errors {
            println!("cargo:warning={}", e.lines().next().unwrap_or(""));
        }
        panic!("invalid WGSL shader(s):\n{}", errors.join("\n"));
    }
}
