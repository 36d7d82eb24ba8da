//! The README and `docs/` stand alone in a clone: they point at nothing outside the
//! repository, and every file path they name in backticks (or link to) exists.

use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// README.md and every docs/*.md, with their text.
fn documents() -> Vec<(PathBuf, String)> {
    let mut files = vec![root().join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .expect("docs/ exists")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    files
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            (p, text)
        })
        .collect()
}

/// Top-level folders whose paths the documents name; a token starting with one of these is
/// taken for a path into the repository.
const TRACKED: &[&str] = &[
    "src/",
    "docs/",
    "tests/",
    "weights/",
    "data/",
    "python/",
    "scripts/",
    "shaders/",
    "examples/",
    "benches/",
];
/// Where commands write their outputs: named in the documents, absent in a clone.
const OUTPUTS: &[&str] = &["out/", "data/generated/"];

/// The inline code spans of `text` outside fenced code blocks (those hold commands and
/// their outputs, which may name files a user makes).
fn inline_code(text: &str) -> Vec<(usize, String)> {
    let mut spans = Vec::new();
    let mut fenced = false;
    for (n, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        for (i, part) in line.split('`').enumerate() {
            if i % 2 == 1 {
                spans.push((n + 1, part.to_string()));
            }
        }
    }
    spans
}

/// Markdown link targets `[text](target)` outside fenced blocks.
fn link_targets(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut fenced = false;
    for (n, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            let after = &rest[i + 2..];
            match after.find(')') {
                Some(j) => {
                    out.push((n + 1, after[..j].to_string()));
                    rest = &after[j..];
                }
                None => break,
            }
        }
    }
    out
}

/// `line` without the markdown link targets that resolve inside the repository from `dir`.
fn without_inner_links(line: &str, dir: &Path) -> String {
    let mut out = line.to_string();
    for (_, target) in link_targets(line) {
        let path = target.split('#').next().unwrap_or("");
        let inside = dir
            .join(path)
            .canonicalize()
            .is_ok_and(|p| p.starts_with(root().canonicalize().unwrap()));
        if inside {
            out = out.replace(&format!("]({target})"), "]()");
        }
    }
    out
}

/// Whether `pattern` (a path that may hold `*` in its last component) names something that
/// exists under the repository root.
fn exists(pattern: &str) -> bool {
    let p = pattern.trim_end_matches('/');
    if !p.contains('*') {
        return root().join(p).exists();
    }
    let (dir, name) = p.rsplit_once('/').unwrap_or((".", p));
    if dir.contains('*') {
        return false;
    }
    let (pre, post) = name.split_once('*').unwrap();
    let post = post.replace('*', "");
    std::fs::read_dir(root().join(dir)).is_ok_and(|rd| {
        rd.filter_map(|e| e.ok()).any(|e| {
            let f = e.file_name().to_string_lossy().into_owned();
            f.starts_with(pre) && f.ends_with(&post)
        })
    })
}

/// The path-like tokens of a code span, stripped of surrounding punctuation.
fn path_tokens(span: &str) -> Vec<String> {
    span.split_whitespace()
        .map(|t| {
            t.trim_start_matches(['(', '[', '"', '\''])
                .trim_end_matches(['.', ',', ';', ':', ')', ']', '"', '\''])
                .to_string()
        })
        .filter(|t| TRACKED.iter().any(|p| t.starts_with(p)))
        .collect()
}

#[test]
fn documents_point_at_nothing_outside_the_repository() {
    let mut problems = Vec::new();
    for (file, text) in documents() {
        let name = file.strip_prefix(root()).unwrap().display().to_string();
        let dir = file.parent().unwrap().to_path_buf();
        for (n, line) in text.lines().enumerate() {
            // A link from docs/ up to the root's files (`[x](../BENCHMARKS.md)`) stays inside
            // the repository; any other `../` leaves it.
            if without_inner_links(line, &dir).contains("../") {
                problems.push(format!(
                    "{name}:{}: a path outside the repository: {line}",
                    n + 1
                ));
            }
            if line.contains("SPEC §") || line.contains("SPEC.md") {
                problems.push(format!(
                    "{name}:{}: cites a specification that is not in the repository (use docs/design.md §n): {line}",
                    n + 1
                ));
            }
        }
        for (n, span) in inline_code(&text) {
            for tok in span.split_whitespace() {
                // A filesystem path, not a ROS topic name (`/rsnet/costmap`, `/camera/image_raw`).
                const ROOTS: [&str; 14] = [
                    "home", "work", "root", "opt", "usr", "etc", "var", "dev", "mnt", "srv",
                    "proc", "sys", "media", "lib",
                ];
                let first = tok.trim_start_matches('/').split('/').next().unwrap_or("");
                let abs = tok.starts_with('/')
                    && tok.len() > 1
                    && tok[1..].contains('/')
                    && ROOTS.contains(&first);
                if abs && !tok.starts_with("/tmp/") {
                    problems.push(format!("{name}:{n}: an absolute path: `{tok}`"));
                }
            }
        }
    }
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
}

#[test]
fn every_file_the_documents_name_exists() {
    let mut problems = Vec::new();
    let mut checked = 0;
    for (file, text) in documents() {
        let name = file.strip_prefix(root()).unwrap().display().to_string();
        for (n, span) in inline_code(&text) {
            for tok in path_tokens(&span) {
                // Placeholders (`src/cli/<cmd>.rs`, `network/{cpu,gpu}`) are not paths.
                if tok.contains(['<', '{', '$']) {
                    continue;
                }
                let as_dir = format!("{}/", tok.trim_end_matches('/'));
                if OUTPUTS.iter().any(|o| as_dir.starts_with(o)) {
                    continue;
                }
                checked += 1;
                if !exists(&tok) {
                    problems.push(format!("{name}:{n}: `{tok}` does not exist"));
                }
            }
        }
        let dir = file.parent().unwrap();
        for (n, target) in link_targets(&text) {
            if target.contains("://") || target.starts_with('#') || target.starts_with("mailto:") {
                continue;
            }
            let path = target.split('#').next().unwrap();
            checked += 1;
            let full = dir.join(path);
            let inside = full
                .canonicalize()
                .map(|p| p.starts_with(root().canonicalize().unwrap()));
            if !matches!(inside, Ok(true)) {
                problems.push(format!(
                    "{name}:{n}: link ({target}) is missing or outside the repository"
                ));
            }
        }
    }
    assert!(problems.is_empty(), "\n{}", problems.join("\n"));
    // The documents do name files: the checks above looked at something.
    assert!(checked > 20, "only {checked} paths found");
}

#[test]
fn the_path_checks_catch_what_they_should() {
    assert!(exists("src/lib.rs") && exists("src/cli/") && exists("data/test_subset/img/*.png"));
    assert!(!exists("src/no_such_file.rs") && !exists("data/test_subset/img/*.jpg"));
    assert_eq!(
        path_tokens("see (src/lib.rs), python/train.py --bundle x ../shared/SPEC.md"),
        vec!["src/lib.rs", "python/train.py"]
    );
    let text = "a `src/a.rs` b\n```\n`src/fenced.rs`\n```\n[l](docs/x.md) `c`";
    let spans: Vec<String> = inline_code(text).into_iter().map(|(_, s)| s).collect();
    assert_eq!(spans, vec!["src/a.rs", "c"]);
    assert_eq!(link_targets(text), vec![(5, "docs/x.md".to_string())]);
    let docs = root().join("docs");
    assert_eq!(
        without_inner_links(
            "see [b](../BENCHMARKS.md) and [s](../../shared/x.md)",
            &docs
        ),
        "see [b]() and [s](../../shared/x.md)"
    );
}

/// The backticked paths in the first column of README's "## Layout" table.
fn layout_table_paths(readme: &str) -> Vec<String> {
    let mut paths = Vec::new();
    let mut inside = false;
    for line in readme.lines() {
        if line.starts_with("## ") {
            inside = line.trim() == "## Layout";
            continue;
        }
        if !inside || !line.starts_with('|') {
            continue;
        }
        let first = line.trim_start_matches('|').split('|').next().unwrap_or("");
        for (i, part) in first.split('`').enumerate() {
            if i % 2 == 1 {
                paths.push(part.trim_end_matches('/').to_string());
            }
        }
    }
    paths
}

/// What the tree has that the layout table must list: every top-level folder (not hidden,
/// not ignored by `.gitignore`'s root entries such as `/target`; `src/` by its modules) and
/// every `src/` module.
fn layout_entries() -> Vec<String> {
    let ignored: Vec<String> = std::fs::read_to_string(root().join(".gitignore"))
        .unwrap_or_default()
        .lines()
        .map(|l| {
            l.trim()
                .trim_start_matches('/')
                .trim_end_matches('/')
                .to_string()
        })
        .filter(|l| !l.is_empty() && !l.contains(['*', '/']))
        .collect();
    let mut out = Vec::new();
    for e in std::fs::read_dir(root()).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        // `src/` itself is listed module by module below.
        if e.path().is_dir() && !name.starts_with('.') && !ignored.contains(&name) && name != "src"
        {
            out.push(name);
        }
    }
    for e in std::fs::read_dir(root().join("src")).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        if e.path().is_dir() || name.ends_with(".rs") {
            out.push(format!("src/{name}"));
        }
    }
    out.sort();
    out
}

#[test]
fn the_readme_layout_table_matches_the_tree() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let listed = layout_table_paths(&readme);
    assert!(
        listed.len() > 10,
        "README.md has no \"## Layout\" table with backticked paths in its first column"
    );
    let mut problems = Vec::new();
    for p in &listed {
        if !root().join(p).exists() {
            problems.push(format!(
                "  listed but not in the tree: `{p}` (remove or rename its row)"
            ));
        }
    }
    for p in layout_entries() {
        if !listed.contains(&p) {
            problems.push(format!(
                "  in the tree but not listed: `{p}` (add it to a row)"
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "README.md's layout table (section \"## Layout\") is out of step with the tree; \
         every top-level folder and every src/ module needs a row (several may share one, \
         as `src/a.rs`, `src/b.rs`):\n{}",
        problems.join("\n")
    );
}

#[test]
fn the_layout_check_reads_the_table() {
    let text = "# x\n## Layout\n\n| path | what |\n|---|---|\n| `src/a.rs`, `src/b/` | two |\n| `docs/` | d `src/not.rs` |\n\n## Next\n| `src/c.rs` | after |\n";
    assert_eq!(layout_table_paths(text), vec!["src/a.rs", "src/b", "docs"]);
}
