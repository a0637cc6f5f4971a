//! The module import graph of both crates has no cycle: a module may use the modules listed
//! before it in the step (docs/PLUGIN_API.md, README "Layout"), never one that uses it back.
//! The graph is read from the sources: an edge `a -> b` for every `crate::b` path (also inside
//! `crate::{...}` groups) in the non-test code of top-level module `a` (its file or folder), and
//! for `super::b` in the files of a folder module; comments and `#[cfg(test)]` code are skipped.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// Module name -> the modules its code names.
type Graph = BTreeMap<String, BTreeSet<String>>;

/// The top-level modules of the crate whose sources are in `dir` (files and folders but the
/// crate root).
fn modules(dir: &Path) -> BTreeSet<String> {
    fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| {
            let path = e.unwrap().path();
            let name = path.file_stem()?.to_str()?.to_string();
            let is_module = path.is_dir() || path.extension().is_some_and(|x| x == "rs");
            (is_module && name != "lib" && name != "main").then_some(name)
        })
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in fs::read_dir(dir).unwrap() {
        let path = e.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|x| x == "rs") {
            out.push(path);
        }
    }
}

/// The code of a source file without its comments and without what follows its first
/// `#[cfg(test)]` (test modules close the files here).
fn code(text: &str) -> String {
    let text = text.split("#[cfg(test)]").next().unwrap_or("");
    text.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The identifiers that directly follow `prefix` in `code`, and with `prefix{`, every
/// identifier that starts a path inside the braces.
fn named_after(code: &str, prefix: &str) -> Vec<String> {
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    let mut names = Vec::new();
    for (at, _) in code.match_indices(prefix) {
        let rest = &code[at + prefix.len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let inner = &group[..group.find('}').unwrap_or(group.len())];
            names.extend(inner.split(',').map(|p| ident(p.trim())));
        } else {
            names.push(ident(rest));
        }
    }
    names
}

fn graph(dir: &Path) -> Graph {
    let mods = modules(dir);
    let mut g = Graph::new();
    let mut files = Vec::new();
    rust_files(dir, &mut files);
    for file in files {
        let rel = file.strip_prefix(dir).unwrap();
        let top = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_str()
            .unwrap();
        let top = top.strip_suffix(".rs").unwrap_or(top).to_string();
        if !mods.contains(&top) {
            continue;
        }
        let code = code(&fs::read_to_string(&file).unwrap());
        let mut names = named_after(&code, "crate::");
        if rel.components().count() > 1 {
            names.extend(named_after(&code, "super::"));
        }
        let edges = g.entry(top.clone()).or_default();
        edges.extend(names.into_iter().filter(|n| *n != top && mods.contains(n)));
    }
    g
}

/// A cycle of `g` as the list of its modules, if there is one (depth-first search).
fn cycle(g: &Graph) -> Option<Vec<String>> {
    fn visit(
        g: &Graph,
        m: &str,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(at) = path.iter().position(|p| p == m) {
            let mut c = path[at..].to_vec();
            c.push(m.to_string());
            return Some(c);
        }
        if done.contains(m) {
            return None;
        }
        path.push(m.to_string());
        for n in g.get(m).into_iter().flatten() {
            if let Some(c) = visit(g, n, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(m.to_string());
        None
    }
    let mut done = BTreeSet::new();
    g.keys()
        .find_map(|m| visit(g, m, &mut Vec::new(), &mut done))
}

#[test]
fn the_cycle_finder_finds_a_cycle() {
    let g: Graph = [("a", "b"), ("b", "c"), ("c", "a"), ("d", "a")]
        .iter()
        .map(|(a, b)| (a.to_string(), BTreeSet::from([b.to_string()])))
        .collect();
    assert_eq!(cycle(&g).unwrap(), ["a", "b", "c", "a"]);
    let mut acyclic = g.clone();
    acyclic.get_mut("c").unwrap().clear();
    assert_eq!(cycle(&acyclic), None);
}

#[test]
fn the_reader_sees_paths_groups_and_skips_comments() {
    let text = "use crate::{alpha::A, beta};\n// crate::gamma\nfn f() { crate::delta::go(); }\n#[cfg(test)]\nuse crate::epsilon;";
    let code = code(text);
    assert_eq!(named_after(&code, "crate::"), ["alpha", "beta", "delta"]);
}

#[test]
fn no_module_of_either_crate_imports_one_that_imports_it_back() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for dir in ["src", "systems/src"] {
        let g = graph(&root.join(dir));
        assert!(g.len() >= 10, "{dir}: only {} modules read", g.len());
        if let Some(c) = cycle(&g) {
            panic!("{dir}: import cycle {}", c.join(" -> "));
        }
    }
}
