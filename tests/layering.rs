//! The library's modules depend on each other in one direction, down the pipeline, with no
//! import cycle, and no library module imports the command line (`src/cli/`); inside each
//! module its files depend on each other one way too.
//!
//! Read from the source: every `crate::<module>` path in a file counts as an edge from the
//! file's top-level module of `src/` to `<module>`; inside a module, `super::x` and
//! `crate::<module>::x` paths are edges between its files (`file_graph`). Comments are left
//! out.
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The top-level module of a source file under `src/` (`infer` for `src/infer/dbscan.rs`).
fn module_of(rel: &Path) -> String {
    let first = rel
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_string_lossy();
    first.trim_end_matches(".rs").to_string()
}

fn strip_comments(src: &str) -> String {
    src.lines()
        .map(|l| match l.find("//") {
            // `//` inside a string literal ("http://") is rare in this code; a URL in a
            // string would only hide an edge, never invent one.
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every Rust source file under `src/`: its path relative to `src/` and its text.
fn sources() -> Vec<(std::path::PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut out = Vec::new();
    let mut stack = vec![root.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let rel = p.strip_prefix(&root).unwrap().to_path_buf();
                out.push((rel, std::fs::read_to_string(&p).unwrap()));
            }
        }
    }
    out
}

/// The items `src/lib.rs` re-exports at the crate root (`pub use error::{Error, Result};`)
/// and the module each comes from, so `crate::Error` counts as an edge to `error`.
fn root_reexports() -> BTreeMap<String, String> {
    let lib =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs")).unwrap();
    let mut out = BTreeMap::new();
    for line in strip_comments(&lib).lines() {
        let Some(rest) = line.trim().strip_prefix("pub use ") else {
            continue;
        };
        let Some((module, items)) = rest.trim_end_matches(';').split_once("::") else {
            continue;
        };
        for item in items.trim_matches(|c| c == '{' || c == '}').split(',') {
            let item = item.trim();
            if !item.is_empty() {
                out.insert(item.to_string(), module.to_string());
            }
        }
    }
    out
}

/// Module -> the top-level modules it names through `crate::` (a module path, a re-exported
/// root item such as `crate::Result`, or a `crate::{...}` list of either).
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let reexports = root_reexports();
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (rel, text) in sources() {
        let m = module_of(&rel);
        if m == "lib" || m == "main" {
            continue;
        }
        let text = strip_comments(&text);
        let deps = g.entry(m.clone()).or_default();
        for (i, _) in text.match_indices("crate::") {
            let after = &text[i + 7..];
            let names: Vec<String> = match after.strip_prefix('{') {
                Some(list) => list[..list.find('}').unwrap_or(list.len())]
                    .split(',')
                    .map(|n| ident(n.trim()))
                    .collect(),
                None => vec![ident(after)],
            };
            for name in names {
                let target = match reexports.get(&name) {
                    Some(module) => module.clone(),
                    None if name.starts_with(|c: char| c.is_ascii_lowercase()) => name,
                    None => continue,
                };
                if target != m {
                    deps.insert(target);
                }
            }
        }
    }
    g
}

/// A cycle of the graph if it has one (depth-first).
fn cycle(g: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        g: &BTreeMap<String, BTreeSet<String>>,
        m: &str,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| p == m) {
            let mut c = path[i..].to_vec();
            c.push(m.to_string());
            return Some(c);
        }
        if done.contains(m) {
            return None;
        }
        path.push(m.to_string());
        for d in g.get(m).into_iter().flatten() {
            if let Some(c) = visit(g, d, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(m.to_string());
        None
    }
    let mut done = BTreeSet::new();
    for m in g.keys() {
        if let Some(c) = visit(g, m, &mut Vec::new(), &mut done) {
            return Some(c);
        }
    }
    None
}

#[test]
fn no_import_cycle_between_top_level_modules() {
    let g = graph();
    assert!(
        g.len() >= 15,
        "found only {:?}",
        g.keys().collect::<Vec<_>>()
    );
    if let Some(c) = cycle(&g) {
        panic!("import cycle between modules: {}", c.join(" -> "));
    }
    // The crate-wide error (`src/error.rs`) wraps the modules' errors, so it sits above them:
    // a module it wraps returns its own error type, never `crate::Error`.
    for m in &g["error"] {
        assert!(
            !g[m].contains("error"),
            "{m} is wrapped by crate::Error and names it back"
        );
    }
}

#[test]
fn no_library_module_imports_the_cli() {
    let g = graph();
    let users: Vec<&String> = g
        .iter()
        .filter(|(m, deps)| m.as_str() != "cli" && deps.contains("cli"))
        .map(|(m, _)| m)
        .collect();
    assert!(users.is_empty(), "library modules importing cli: {users:?}");
    // And the command line is the binary's (`src/main.rs`), not a module of the library.
    let lib =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs")).unwrap();
    assert!(
        !strip_comments(&lib).contains("mod cli"),
        "src/lib.rs declares the cli module"
    );
    let main =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/main.rs")).unwrap();
    assert!(
        main.contains("mod cli;"),
        "src/main.rs does not own the cli module"
    );
}

#[test]
fn evaluation_is_apart_from_inference_and_the_agent() {
    let g = graph();
    for m in ["infer", "agent", "embed", "nn"] {
        assert!(
            !g[m].contains("eval"),
            "{m} imports eval: evaluation must not feed inference or the inferred-RM agent"
        );
    }
}

/// Control: the checks do see an edge and a cycle when there is one.
#[test]
fn the_cycle_check_finds_a_cycle() {
    let mut g = graph();
    assert!(g["infer"].contains("rm"), "infer -> rm edge not read");
    // `use crate::{Error, Result};` in the agent is an edge to `error`.
    assert!(g["agent"].contains("error"), "agent -> error edge not read");
    assert!(cycle(&g).is_none());
    // A module wrapped by crate::Error that returned crate::Error would close a cycle.
    let mut back = g.clone();
    back.get_mut("robot").unwrap().insert("error".into());
    assert!(cycle(&back).is_some(), "robot -> error -> robot not found");
    g.get_mut("rm").unwrap().insert("infer".into());
    let c = cycle(&g).expect("the added rm -> infer edge closes a cycle");
    assert!(
        c.contains(&"rm".to_string()) && c.contains(&"infer".to_string()),
        "{c:?}"
    );
}

/// The first identifier of each entry of a `{...}` list (`rest` starts after the `{`),
/// nested lists skipped: `dbscan::{a, b}, neighbours}` gives `dbscan` and `neighbours`.
fn list_heads(rest: &str) -> Vec<String> {
    let mut heads = vec![String::new()];
    let (mut depth, mut at_start) = (0usize, true);
    for c in rest.chars() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => break,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                heads.push(String::new());
                at_start = true;
            }
            c if depth == 0 && at_start => {
                if c.is_ascii_alphanumeric() || c == '_' {
                    heads.last_mut().unwrap().push(c);
                } else if !c.is_whitespace() {
                    at_start = false;
                }
            }
            _ => {}
        }
    }
    heads.retain(|h| !h.is_empty());
    heads
}

/// The names after each occurrence of `prefix` in `text`: `super::dbscan::x` and
/// `super::{dbscan::x, neighbours}` give `dbscan` (and `neighbours`). An occurrence right
/// before or after another `super::` is a longer path, not this one.
fn names_after(text: &str, prefix: &str) -> Vec<String> {
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let mut out = Vec::new();
    for (i, _) in text.match_indices(prefix) {
        if text[..i].ends_with("super::") {
            continue;
        }
        let after = &text[i + prefix.len()..];
        if after.starts_with("super::") {
            continue;
        }
        match after.strip_prefix('{') {
            Some(list) => out.extend(list_heads(list)),
            None => out.push(ident(after)),
        }
    }
    out
}

/// The items `src/<module>/mod.rs` re-exports from its files (`pub use dbscan::{dbscan,
/// NeighbourSearch};`) and the file each comes from, so `super::NeighbourSearch` counts as
/// an edge to `dbscan`.
fn module_reexports(text: &str, files: &BTreeSet<String>) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for (i, _) in text.match_indices("pub use ") {
        let stmt = &text[i + 8..];
        let stmt = stmt[..stmt.find(';').unwrap_or(stmt.len())].trim();
        let stmt = stmt.strip_prefix("self::").unwrap_or(stmt);
        let Some((file, items)) = stmt.split_once("::") else {
            continue;
        };
        if !files.contains(file) {
            continue;
        }
        for item in items.trim_matches(|c| c == '{' || c == '}').split(',') {
            // `x as y` re-exports `y`.
            if let Some(name) = item.split_whitespace().last() {
                out.insert(name.to_string(), file.to_string());
            }
        }
    }
    out
}

/// The files of top-level module `module` (`dbscan` for `src/infer/dbscan.rs`, `backbone`
/// for everything under `src/nn/backbone/`) and the ones each names: a sibling through
/// `super::x` (`super::super::x` one folder down, and in a `#[cfg(test)]` module, where
/// `super::` is the file itself) or `crate::<module>::x`, directly or through an item its
/// `mod.rs` re-exports from `x`. `mod.rs` is the module's root, which declares and
/// re-exports the files; names of its own items (`super::Error`) are not edges.
fn file_graph(module: &str) -> BTreeMap<String, BTreeSet<String>> {
    let files: Vec<(Vec<String>, String)> = sources()
        .into_iter()
        .filter_map(|(rel, text)| {
            let parts: Vec<String> = rel
                .components()
                .map(|c| {
                    c.as_os_str()
                        .to_string_lossy()
                        .trim_end_matches(".rs")
                        .to_string()
                })
                .collect();
            (parts.len() >= 2 && parts[0] == module).then(|| (parts[1..].to_vec(), text))
        })
        .collect();
    let names: BTreeSet<String> = files
        .iter()
        .map(|(p, _)| p[0].clone())
        .filter(|n| n != "mod")
        .collect();
    let reexports = files
        .iter()
        .find(|(p, _)| p == &["mod"])
        .map(|(_, text)| module_reexports(&strip_comments(text), &names))
        .unwrap_or_default();
    let mut g: BTreeMap<String, BTreeSet<String>> =
        names.iter().map(|n| (n.clone(), BTreeSet::new())).collect();
    for (parts, text) in &files {
        if parts[0] == "mod" {
            continue;
        }
        let me = &parts[0];
        // How many `super::` lead from this file to the module: 1 for `dbscan.rs`, 2 for
        // `backbone/resnet.rs`, 1 for `backbone/mod.rs`.
        let depth = parts.len() - usize::from(parts.last().is_some_and(|p| p == "mod"));
        let text = strip_comments(text);
        // The unit-test module (at the end of the file) is one level further down.
        let (code, tests) = text.split_at(text.find("\n#[cfg(test)]").unwrap_or(text.len()));
        let crate_prefix = format!("crate::{module}::");
        let mut found = Vec::new();
        for (part, depth) in [(code, depth), (tests, depth + 1)] {
            found.extend(names_after(part, &"super::".repeat(depth)));
            found.extend(names_after(part, &crate_prefix));
        }
        let deps = g.get_mut(me).unwrap();
        for name in found {
            let target = if names.contains(&name) {
                name
            } else if let Some(file) = reexports.get(&name) {
                file.clone()
            } else {
                continue;
            };
            if &target != me {
                deps.insert(target);
            }
        }
    }
    g
}

/// The top-level modules of `src/` that are folders of files (`infer`, `nn`, ...).
fn folder_modules() -> BTreeSet<String> {
    sources()
        .into_iter()
        .filter(|(rel, _)| rel.components().count() >= 2)
        .map(|(rel, _)| module_of(&rel))
        .collect()
}

/// Inside every top-level module the files depend on each other one way: no import cycle
/// between the files of `src/<module>/`.
#[test]
fn no_import_cycle_between_the_files_of_a_module() {
    let modules = folder_modules();
    for m in ["infer", "nn", "demo", "rm", "sim", "cli"] {
        assert!(modules.contains(m), "{m} not found in {modules:?}");
    }
    for m in &modules {
        let g = file_graph(m);
        if let Some(c) = cycle(&g) {
            panic!("import cycle between the files of {m}: {}", c.join(" -> "));
        }
    }
}

/// Control: the file graph reads each kind of path, and finds a cycle when one is added.
#[test]
fn the_file_cycle_check_finds_a_cycle() {
    let infer = file_graph("infer");
    // `use super::neighbours::NeighbourIndex;`: a path through a sibling.
    assert!(infer["dbscan"].contains("neighbours"), "{infer:?}");
    // `use super::clustering::{Clustering, DbscanParams};` in the index.
    assert!(infer["neighbours"].contains("clustering"), "{infer:?}");
    // `super::dbscan::{dbscan, Clustering, DbscanParams}` in the pipeline.
    assert!(infer["pipeline"].contains("dbscan"), "{infer:?}");
    // `crate::demo::Result` in the expert is the item mod.rs re-exports from error.rs.
    let demo = file_graph("demo");
    assert!(demo["expert"].contains("error"), "{demo:?}");
    assert!(demo["set"].contains("dataset"), "{demo:?}");
    // `super::graph::{...}` in nn/backbone/mod.rs (one folder down: `super::` is nn) is an
    // edge from backbone to graph.
    let nn = file_graph("nn");
    assert!(nn["backbone"].contains("graph"), "{nn:?}");
    // The lists and paths the graph reads.
    assert_eq!(
        list_heads("dbscan::{a, b}, neighbours, self} rest"),
        ["dbscan", "neighbours", "self"]
    );
    assert_eq!(
        names_after("use super::super::x; use super::y::Z;", "super::"),
        ["y"]
    );
    assert!(cycle(&infer).is_none());
    // Injected: the index naming DBSCAN again closes the circle there was.
    let mut back = infer.clone();
    back.get_mut("neighbours").unwrap().insert("dbscan".into());
    let c = cycle(&back).expect("neighbours -> dbscan -> neighbours not found");
    assert!(
        c.contains(&"neighbours".to_string()) && c.contains(&"dbscan".to_string()),
        "{c:?}"
    );
    // Re-exports of mod.rs are read, so a path through one (`super::DatasetError`) is an edge.
    let files: BTreeSet<String> = ["dataset", "error", "expert"].map(String::from).into();
    let re = module_reexports("pub use error::{DatasetError, Result};", &files);
    assert_eq!(re.get("DatasetError").map(String::as_str), Some("error"));
}

/// `nn` in layers: the IR (ONNX messages, graph) <- autodiff <- lowering (NCHWc, fused
/// kernels) <- sessions (runtime) <- training <- models, with no cycle. A layer never names
/// one above it.
#[test]
fn nn_is_layered_without_cycles() {
    let g = file_graph("nn");
    for m in [
        "onnx", "graph", "autodiff", "nchwc", "fused", "runtime", "train", "qnet",
    ] {
        assert!(g.contains_key(m), "nn::{m} not found in {:?}", g.keys());
    }
    if let Some(c) = cycle(&g) {
        panic!("import cycle inside nn: {}", c.join(" -> "));
    }
    let layers: [&[&str]; 6] = [
        &["onnx", "graph"],
        &["autodiff"],
        &["nchwc", "fused"],
        &["runtime"],
        &["train"],
        &[
            "qnet",
            "window",
            "backbone",
            "embedder",
            "imagenet",
            "reference",
            "torch",
        ],
    ];
    let level = |m: &str| layers.iter().position(|l| l.contains(&m));
    for (m, deps) in &g {
        for d in deps {
            if let (Some(a), Some(b)) = (level(m), level(d)) {
                assert!(
                    b <= a,
                    "nn::{m} (layer {a}) names nn::{d} (layer {b}, above it)"
                );
            }
        }
    }
    // Control: the graph reads the edges, and an edge back closes a cycle.
    assert!(g["nchwc"].contains("autodiff") && g["autodiff"].contains("graph"));
    let mut back = g.clone();
    back.get_mut("graph").unwrap().insert("nchwc".into());
    assert!(cycle(&back).is_some());
}

/// `unsafe` lives only in the simulator and GL layers (`src/sim/`, `src/render/`), and every
/// `unsafe` block or impl there has a `// SAFETY:` reason on one of the lines just above it.
#[test]
fn unsafe_only_in_the_simulator_and_gl_layers() {
    let mut outside = Vec::new();
    let mut unexplained = Vec::new();
    let mut blocks = 0;
    for (rel, text) in sources() {
        let m = module_of(&rel);
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            let code = strip_comments(line);
            let is_unsafe = ["unsafe {", "unsafe impl", "unsafe extern"]
                .iter()
                .any(|k| code.contains(k));
            if !is_unsafe {
                continue;
            }
            blocks += 1;
            let at = format!("{}:{}", rel.display(), i + 1);
            if m != "sim" && m != "render" {
                outside.push(at);
                continue;
            }
            let reason = lines[i.saturating_sub(4)..=i]
                .iter()
                .any(|l| l.contains("SAFETY:"));
            if !reason && !code.contains("unsafe extern") {
                unexplained.push(at);
            }
        }
    }
    assert!(
        blocks > 10,
        "found only {blocks} unsafe blocks: is the scan reading src/?"
    );
    assert!(
        outside.is_empty(),
        "unsafe outside src/sim and src/render: {outside:?}"
    );
    assert!(
        unexplained.is_empty(),
        "unsafe without a // SAFETY: reason: {unexplained:?}"
    );
}
