//! The crate's layering, checked: every file's `crate::`/`super::` imports point only to its
//! own layer or below (the order in `LAYERS`, as docs/architecture.md describes), and no
//! files import one another in a circle. A parent `mod.rs` declaring and re-exporting its
//! children is not counted as an import of them.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Top-level modules from the bottom layer up; modules on one line share a layer.
const LAYERS: &[&[&str]] = &[
    &["error", "geometry", "duo", "rgbd"],
    &["image"],
    &["lab"],
    &["features", "sequence"],
    &["covariance"],
    &["integral"],
    &["distance"],
    &["metrics", "overlay", "master"],
    &["engine"],
    &["gpu"],
    &["backend"],
    &["tracker"],
    &["runner"],
    &["evaluate"],
    &["optimiser", "camera"],
    &["report"],
    &["cli"],
];

fn layer(top: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&top))
}

/// Module path of a source file: `src/a/b.rs` and `src/a/b/mod.rs` are `a::b`.
fn module_of(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs").to_string();
    if stem != "mod" {
        parts.push(stem);
    }
    parts
}

fn files(dir: &Path, root: &Path, out: &mut BTreeMap<Vec<String>, String>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            files(&p, root, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            let m = module_of(p.strip_prefix(root).unwrap());
            if !m.is_empty() && m != ["lib"] && m != ["main"] {
                out.insert(m, std::fs::read_to_string(&p).unwrap());
            }
        }
    }
}

/// Code without comments, string literals (doc links and messages are not imports) and
/// `#[cfg(test)]` items (a unit test may drive its module through the layers above).
fn code_only(src: &str) -> String {
    let mut out = String::new();
    let mut skipping = false;
    let mut depth = 0i64;
    let mut opened = false;
    for line in src.lines() {
        if !skipping && line.starts_with("#[cfg(test)]") {
            (skipping, depth, opened) = (true, 0, false);
        }
        if skipping {
            for c in line.chars() {
                match c {
                    '{' => {
                        depth += 1;
                        opened = true;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            if (opened && depth <= 0) || (!opened && line.trim_end().ends_with(';')) {
                skipping = false;
            }
            out.push('\n');
            continue;
        }
        let mut s = String::new();
        let mut in_str = false;
        let mut prev = ' ';
        let chars: Vec<char> = line.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            let c = chars[i];
            if !in_str && c == '/' && chars.get(i + 1) == Some(&'/') {
                break;
            }
            if c == '"' && prev != '\\' {
                in_str = !in_str;
            } else if !in_str {
                s.push(c);
            }
            prev = if prev == '\\' && c == '\\' { ' ' } else { c };
            i += 1;
        }
        out.push_str(&s);
        out.push('\n');
    }
    out
}

/// Paths named after `crate::` or `super::` (including inside `use a::{b, c::d}` groups),
/// as module paths relative to the crate root.
fn imported_paths(me: &[String], is_mod_rs: bool, code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let bytes: Vec<char> = code.chars().collect();
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    let mut i = 0;
    while i < bytes.len() {
        let rest: String = bytes[i..bytes.len().min(i + 7)].iter().collect();
        let start_ok = i == 0 || !ident(bytes[i - 1]);
        let base: Option<(Vec<String>, usize)> = if start_ok && rest.starts_with("crate::") {
            Some((vec![], 7))
        } else if start_ok && rest.starts_with("super::") {
            // the parent of this module (of the file's module for non-mod.rs files)
            let mut b = me.to_vec();
            let _ = is_mod_rs;
            b.pop();
            Some((b, 7))
        } else {
            None
        };
        if let Some((mut base, skip)) = base {
            let mut j = i + skip;
            // further super:: segments
            loop {
                let r: String = bytes[j..bytes.len().min(j + 7)].iter().collect();
                if r.starts_with("super::") {
                    base.pop();
                    j += 7;
                } else {
                    break;
                }
            }
            // read a path with an optional brace group
            let mut path = base.clone();
            let mut seg = String::new();
            while j < bytes.len() {
                let c = bytes[j];
                if ident(c) {
                    seg.push(c);
                    j += 1;
                } else if c == ':' && bytes.get(j + 1) == Some(&':') {
                    path.push(std::mem::take(&mut seg));
                    j += 2;
                    if bytes.get(j) == Some(&'{') {
                        // a group: each comma-separated entry's leading segments
                        let mut depth = 0;
                        let mut entry = String::new();
                        while j < bytes.len() {
                            let c = bytes[j];
                            if c == '{' {
                                depth += 1;
                                if depth > 1 {
                                    entry.push(c);
                                }
                            } else if c == '}' {
                                depth -= 1;
                                if depth == 0 {
                                    break;
                                }
                                entry.push(c);
                            } else if c == ',' && depth == 1 {
                                let mut p = path.clone();
                                p.extend(entry.split("::").map(|s| s.trim().trim_start_matches('{').to_string()));
                                out.push(p);
                                entry.clear();
                            } else {
                                entry.push(c);
                            }
                            j += 1;
                        }
                        let mut p = path.clone();
                        p.extend(entry.split("::").map(|s| s.trim().trim_start_matches('{').to_string()));
                        out.push(p);
                        path.clear();
                        break;
                    }
                } else {
                    break;
                }
            }
            if !path.is_empty() {
                if !seg.is_empty() {
                    path.push(seg);
                }
                out.push(path);
            }
            i = j.max(i + 1);
        } else {
            i += 1;
        }
    }
    out
}

/// The longest prefix of `path` that is a module with a file.
fn resolve<'a>(path: &[String], mods: &'a BTreeMap<Vec<String>, String>) -> Option<&'a Vec<String>> {
    (1..=path.len()).rev().find_map(|k| mods.get_key_value(&path[..k]).map(|(m, _)| m))
}

#[test]
fn imports_point_down_the_layers_and_files_form_no_circle() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut mods = BTreeMap::new();
    files(&root, &root, &mut mods);
    let mod_rs: BTreeSet<Vec<String>> = {
        let mut s = BTreeSet::new();
        fn walk(d: &Path, root: &Path, s: &mut BTreeSet<Vec<String>>) {
            for e in std::fs::read_dir(d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    walk(&p, root, s);
                } else if p.file_name().is_some_and(|n| n == "mod.rs") {
                    s.insert(module_of(p.strip_prefix(root).unwrap()));
                }
            }
        }
        walk(&root, &root, &mut s);
        s
    };
    let mut edges: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    let mut upward = Vec::new();
    for (m, src) in &mods {
        let code = code_only(src);
        for p in imported_paths(m, mod_rs.contains(m), &code) {
            let Some(t) = resolve(&p, &mods) else { continue };
            if t == m || (t.len() > m.len() && t.starts_with(m)) {
                continue; // itself, or a parent re-exporting its own children
            }
            edges.entry(m.clone()).or_default().insert(t.clone());
            let (lm, lt) = (layer(&m[0]), layer(&t[0]));
            assert!(lm.is_some(), "module {} is in no layer of LAYERS", m[0]);
            assert!(lt.is_some(), "module {} is in no layer of LAYERS", t[0]);
            if lt > lm {
                upward.push(format!("{} -> {}", m.join("::"), t.join("::")));
            }
        }
    }
    assert!(upward.is_empty(), "imports up the layers:\n{}", upward.join("\n"));
    // circles: Tarjan's strongly connected components
    let names: Vec<&Vec<String>> = mods.keys().collect();
    let idx: BTreeMap<&Vec<String>, usize> = names.iter().enumerate().map(|(i, n)| (*n, i)).collect();
    let adj: Vec<Vec<usize>> =
        names.iter().map(|n| edges.get(*n).map(|s| s.iter().map(|t| idx[t]).collect()).unwrap_or_default()).collect();
    let n = names.len();
    let (mut index, mut low, mut on) = (vec![usize::MAX; n], vec![0; n], vec![false; n]);
    let (mut stack, mut next, mut circles) = (Vec::new(), 0, Vec::new());
    #[allow(clippy::too_many_arguments)]
    fn visit(
        v: usize,
        adj: &[Vec<usize>],
        index: &mut [usize],
        low: &mut [usize],
        on: &mut [bool],
        stack: &mut Vec<usize>,
        next: &mut usize,
        circles: &mut Vec<Vec<usize>>,
    ) {
        index[v] = *next;
        low[v] = *next;
        *next += 1;
        stack.push(v);
        on[v] = true;
        for &w in &adj[v] {
            if index[w] == usize::MAX {
                visit(w, adj, index, low, on, stack, next, circles);
                low[v] = low[v].min(low[w]);
            } else if on[w] {
                low[v] = low[v].min(index[w]);
            }
        }
        if low[v] == index[v] {
            let mut c = Vec::new();
            loop {
                let w = stack.pop().unwrap();
                on[w] = false;
                c.push(w);
                if w == v {
                    break;
                }
            }
            if c.len() > 1 {
                circles.push(c);
            }
        }
    }
    for v in 0..n {
        if index[v] == usize::MAX {
            visit(v, &adj, &mut index, &mut low, &mut on, &mut stack, &mut next, &mut circles);
        }
    }
    let text: Vec<String> =
        circles.iter().map(|c| c.iter().map(|&i| names[i].join("::")).collect::<Vec<_>>().join(", ")).collect();
    assert!(circles.is_empty(), "files importing one another in a circle:\n{}", text.join("\n"));
}

#[test]
fn the_checker_sees_imports() {
    let me = vec!["camera".to_string(), "follow".to_string()];
    let got = imported_paths(&me, false, "use super::ptz::{Camera, Snapshot};\nuse crate::engine::{cpu::CpuEngine, CovEngine};\nlet x = crate::tracker::Tracker::new();");
    let s: Vec<String> = got.iter().map(|p| p.join("::")).collect();
    assert!(s.contains(&"camera::ptz::Camera".to_string()), "{s:?}");
    assert!(s.contains(&"engine::cpu::CpuEngine".to_string()), "{s:?}");
    assert!(s.contains(&"tracker::Tracker::new".to_string()), "{s:?}");
    assert_eq!(code_only("let a = \"crate::x\"; // crate::y\n"), "let a = ; \n");
    assert_eq!(code_only("#[cfg(test)]\nmod tests {\n    use crate::cli;\n}\nfn f() {}\n").trim(), "fn f() {}");
}
