//! The crate's module graph has no cycle between top-level modules (`crate::a` importing
//! `crate::b`), and between the sibling files of one module (`src/a/x.rs` importing
//! `super::y` or `crate::a::y`) only the one named below. Each cycle found is named with its
//! modules. The graph is the
//! one docs/design.md §7 draws; a workspace split along it needs no cycle cut.
//!
//! Read from the source text: `crate::name` and `super::name` paths outside comments and
//! outside `#[cfg(test)] mod tests` blocks (tests may reach across; the product may not).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Module path of every `.rs` file under `src/` (`src/a/mod.rs` → `["a"]`,
/// `src/a/b.rs` → `["a", "b"]`), with its text.
fn modules(src: &Path) -> BTreeMap<Vec<String>, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let rel = p.strip_prefix(src).unwrap().with_extension("");
                let mut m: Vec<String> = rel
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect();
                if m.last().is_some_and(|l| l == "mod") {
                    m.pop();
                }
                if m == ["lib"] || m == ["main"] {
                    m.clear();
                }
                out.insert(m, std::fs::read_to_string(&p).unwrap());
            }
        }
    }
    out
}

/// `text` without line comments and without its `#[cfg(test)] mod tests { … }` block.
fn product_code(text: &str) -> String {
    let cut = text.find("#[cfg(test)]\nmod tests").unwrap_or(text.len());
    text[..cut]
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The identifiers that follow each occurrence of `prefix` (`crate::`, `super::`), with
/// the one after it when the path goes on (`crate::a::b` → `("a", Some("b"))`).
fn paths<'a>(text: &'a str, prefix: &str) -> Vec<(&'a str, Option<&'a str>)> {
    let ident = |s: &'a str| -> &'a str {
        let end = s
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or(s.len());
        &s[..end]
    };
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find(prefix) {
        let before = rest[..i].chars().last();
        rest = &rest[i + prefix.len()..];
        if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':' || c == '$') {
            continue; // part of a longer path (`$crate::`, `a::super::`)
        }
        let a = ident(rest);
        let next = rest[a.len()..]
            .strip_prefix("::")
            .map(ident)
            .filter(|b| !b.is_empty());
        if !a.is_empty() {
            out.push((a, next));
        }
    }
    out
}

type Graph = BTreeMap<String, BTreeSet<String>>;

/// (top-level graph, sibling graph "a/x" → "a/y").
fn graphs(mods: &BTreeMap<Vec<String>, String>) -> (Graph, Graph) {
    let (mut top, mut sib) = (Graph::new(), Graph::new());
    for (m, text) in mods {
        let Some(first) = m.first() else { continue };
        let code = product_code(text);
        for (a, b) in paths(&code, "crate::") {
            if a != first {
                top.entry(first.clone()).or_default().insert(a.to_string());
            } else if let (Some(b), Some(own)) = (b, m.get(1)) {
                if b != own && mods.contains_key(&vec![first.clone(), b.to_string()]) {
                    sib.entry(format!("{first}/{own}"))
                        .or_default()
                        .insert(format!("{first}/{b}"));
                }
            }
        }
        if m.len() == 2 {
            for (b, _) in paths(&code, "super::") {
                if b != m[1] && mods.contains_key(&vec![m[0].clone(), b.to_string()]) {
                    sib.entry(format!("{}/{}", m[0], m[1]))
                        .or_default()
                        .insert(format!("{}/{b}", m[0]));
                }
            }
        }
    }
    (top, sib)
}

/// Strongly connected components of more than one node (Tarjan).
fn cycles(g: &Graph) -> Vec<Vec<String>> {
    struct T<'g> {
        g: &'g Graph,
        index: BTreeMap<&'g str, usize>,
        low: BTreeMap<&'g str, usize>,
        stack: Vec<&'g str>,
        on: BTreeSet<&'g str>,
        out: Vec<Vec<String>>,
    }
    fn visit<'g>(t: &mut T<'g>, v: &'g str) {
        let i = t.index.len();
        t.index.insert(v, i);
        t.low.insert(v, i);
        t.stack.push(v);
        t.on.insert(v);
        for w in t.g.get(v).into_iter().flatten() {
            let w = w.as_str();
            if !t.index.contains_key(w) {
                visit(t, w);
                let lw = t.low[w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(lw);
            } else if t.on.contains(w) {
                let iw = t.index[w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(iw);
            }
        }
        if t.low[v] == t.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on.remove(w);
                comp.push(w.to_string());
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                t.out.push(comp);
            }
        }
    }
    let mut t = T {
        g,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        out: Vec::new(),
    };
    let nodes: BTreeSet<&str> = g
        .iter()
        .flat_map(|(k, vs)| std::iter::once(k.as_str()).chain(vs.iter().map(String::as_str)))
        .collect();
    for v in nodes {
        if !t.index.contains_key(v) {
            visit(&mut t, v);
        }
    }
    t.out
}

#[test]
fn the_module_graph_has_no_cycle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mods = modules(&src);
    let (top, sib) = graphs(&mods);
    for (a, bs) in &top {
        eprintln!(
            "{a} -> {}",
            bs.iter().cloned().collect::<Vec<_>>().join(", ")
        );
    }
    let (ct, cs) = (cycles(&top), cycles(&sib));
    assert!(ct.is_empty(), "cycles between top-level modules: {ct:?}");
    // The one cycle left, by name: the f32 GEMM dispatches to the bf16 kernels, which take
    // the f32 GEMM's packed operands (whose bf16 copy they own), and the bf16 kernel is
    // chosen (`precision`) by timing the GEMM. Breaking it means moving the packed operand
    // apart from both; a new cycle, or this one gone, fails here.
    let known: Vec<Vec<String>> = vec![vec![
        "cpu/gemm".into(),
        "cpu/gemm_bf16".into(),
        "cpu/precision".into(),
    ]];
    assert_eq!(cs, known, "cycles between sibling files");
    // The graph is read at all: the library's root imports, and the CLI is imported by none.
    assert!(top.get("engine").is_some_and(|d| d.contains("backend")));
    assert!(top.iter().all(|(a, d)| a == "cli" || !d.contains("cli")));
}

#[test]
fn a_cycle_is_found_and_named() {
    let mut g = Graph::new();
    for (a, b) in [("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")] {
        g.entry(a.into()).or_default().insert(b.into());
    }
    assert_eq!(cycles(&g), vec![vec!["a", "b", "c"]]);
    g.get_mut("c").unwrap().remove("a");
    assert!(cycles(&g).is_empty());
    let text = "use crate::gpu::kernel::X; // crate::cli\nlet y = super::sib::f(); $crate::no";
    assert_eq!(
        paths(&product_code(text), "crate::"),
        vec![("gpu", Some("kernel"))]
    );
    assert_eq!(paths(text, "super::"), vec![("sib", Some("f"))]);
}
