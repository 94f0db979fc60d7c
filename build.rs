//! Build script: validates every WGSL kernel in `shaders/` with naga (the same front end
//! wgpu uses), so a shader error fails the build naming the file and line. Kernels are
//! validated as the GPU engine compiles them: `shaders/lib_*.wgsl` (helper libraries,
//! no entry point) prepended to each kernel file.

use std::fs;
use std::path::Path;

fn main() {
    let dir = Path::new("shaders");
    println!("cargo:rerun-if-changed=shaders");
    let Ok(rd) = fs::read_dir(dir) else {
        return;
    };
    let mut files: Vec<_> =
        rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e == "wgsl")).collect();
    files.sort();
    let is_lib = |p: &Path| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("lib_"));
    let mut prelude = String::new();
    let mut prelude_parts: Vec<(String, usize)> = Vec::new(); // (file, lines)
    for p in files.iter().filter(|p| is_lib(p)) {
        println!("cargo:rerun-if-changed={}", p.display());
        let src = fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let src = if src.ends_with('\n') { src } else { src + "\n" };
        prelude_parts.push((p.display().to_string(), src.lines().count()));
        prelude.push_str(&src);
    }
    let mut errors = Vec::new();
    for p in files.iter().filter(|p| !is_lib(p)) {
        println!("cargo:rerun-if-changed={}", p.display());
        let src = fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let full = format!("{prelude}{src}");
        // maps a line of `full` (1-based) to (file, line)
        let locate = |line: usize| -> (String, usize) {
            let mut l = line;
            for (f, n) in &prelude_parts {
                if l <= *n {
                    return (f.clone(), l);
                }
                l -= n;
            }
            (p.display().to_string(), l)
        };
        let module = match naga::front::wgsl::parse_str(&full) {
            Ok(m) => m,
            Err(e) => {
                let (f, l) = e
                    .location(&full)
                    .map(|loc| locate(loc.line_number as usize))
                    .unwrap_or((p.display().to_string(), 0));
                errors.push(format!("{f}:{l}: WGSL parse error: {}", e.emit_to_string(&full)));
                continue;
            }
        };
        let mut v =
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty());
        if let Err(e) = v.validate(&module) {
            let (f, l) =
                e.location(&full).map(|loc| locate(loc.line_number as usize)).unwrap_or((p.display().to_string(), 0));
            errors.push(format!("{f}:{l}: WGSL validation error: {}", e.emit_to_string(&full)));
            continue;
        }
        if !module.entry_points.iter().any(|ep| ep.name == "main") {
            errors.push(format!("{}: kernel has no `main` entry point", p.display()));
        }
    }
    if !errors.is_empty() {
        for e in &errors {
            println!("cargo:warning={}", e.lines().next().unwrap_or(""));
        }
        panic!("invalid WGSL shader(s):\n{}", errors.join("\n"));
    }
}
