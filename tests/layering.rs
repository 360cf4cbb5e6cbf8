//! The library's modules depend on each other in one direction, down the pipeline, with no
//! import cycle, and no library module imports the command line (`src/cli/`).
//!
//! Read from the source: every `crate::<module>` path in a file counts as an edge from the
//! file's top-level module of `src/` to `<module>` (`super::` stays inside a module). Comments
//! are left out.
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

/// The submodules of `nn` (`backbone` for `src/nn/backbone/`) and the ones each names
/// through `super::` or `crate::nn::`.
fn nn_graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (rel, text) in sources() {
        let parts: Vec<String> = rel
            .components()
            .map(|c| {
                c.as_os_str()
                    .to_string_lossy()
                    .trim_end_matches(".rs")
                    .to_string()
            })
            .collect();
        if parts.first().map(String::as_str) != Some("nn") || parts.len() < 2 || parts[1] == "mod" {
            continue;
        }
        let m = parts[1].clone();
        // In src/nn/backbone/*.rs, `super::` is backbone itself and `super::super::` is nn.
        let nn_prefixes: &[&str] = if parts.len() > 2 {
            &["super::super::", "crate::nn::"]
        } else {
            &["super::", "crate::nn::"]
        };
        let text = strip_comments(&text);
        let deps = g.entry(m.clone()).or_default();
        for prefix in nn_prefixes {
            for (i, _) in text.match_indices(prefix) {
                if *prefix == "super::" && text[..i].ends_with("super::") {
                    continue;
                }
                let name: String = text[i + prefix.len()..]
                    .chars()
                    .take_while(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_')
                    .collect();
                if !name.is_empty() && name != m {
                    deps.insert(name);
                }
            }
        }
    }
    // Names that are items of nn/mod.rs (`super::graph_err`, `super::Result`) are not modules.
    let modules: BTreeSet<String> = g.keys().cloned().collect();
    for deps in g.values_mut() {
        deps.retain(|d| modules.contains(d));
    }
    g
}

/// `nn` in layers: the IR (ONNX messages, graph) <- autodiff <- lowering (NCHWc, fused
/// kernels) <- sessions (runtime) <- training <- models, with no cycle. A layer never names
/// one above it.
#[test]
fn nn_is_layered_without_cycles() {
    let g = nn_graph();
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
