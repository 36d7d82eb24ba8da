//! Every command in README.md's `sh` blocks runs as written from the repository root and
//! exits 0. `cargo run --release -- ARGS` runs this build's `rsnet`, `cargo run --release
//! --example NAME -- ARGS` its example binary; plain shell lines (`mkdir`) run as they are.
//! The lines are run in order, by `sh`, in a scratch folder that links the repository's
//! `assets/`, `data/` and `weights/`, so the commands' `out/` lands there and their globs
//! and relative paths read what a clone has. Skipped, and named in the output: the test
//! command itself and the builds (`cargo test`, `cargo build`), and what needs Python.
//! A `--backend gpu` line without a GPU adapter is skipped unless `RSNET_REQUIRE_GPU=1`.
//! The same for every `sh` block of `docs/*.md`, less the lines [`docs_skip`] names.

#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The command lines of the `sh` blocks of `text`, continuation lines (`\`) joined.
fn sh_lines(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_sh = false;
    let mut pending = String::new();
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with("```") {
            in_sh = !in_sh && t == "```sh";
            continue;
        }
        if !in_sh || t.is_empty() || t.starts_with('#') {
            continue;
        }
        match t.strip_suffix('\\') {
            Some(head) => {
                pending.push_str(head.trim_end());
                pending.push(' ');
            }
            None => {
                pending.push_str(t);
                out.push(std::mem::take(&mut pending));
            }
        }
    }
    out
}

/// What to do with one README line: the shell line to run, or why it is not run here.
fn translate(line: &str, bin: &Path, examples: &Path) -> Result<String, &'static str> {
    const RUN: &str = "cargo run --release -- ";
    const EXAMPLE: &str = "cargo run --release --example ";
    if let Some(rest) = line.strip_prefix(RUN) {
        return Ok(format!("'{}' {rest}", bin.display()));
    }
    if let Some(rest) = line.strip_prefix(EXAMPLE) {
        let (name, args) = rest.split_once(' ').unwrap_or((rest, ""));
        let args = args.trim_start();
        let args = args.strip_prefix("--").unwrap_or(args).trim_start();
        return Ok(format!("'{}' {args}", examples.join(name).display()));
    }
    if line.starts_with("cargo ") {
        return Err("a cargo build or the test command itself");
    }
    if line.contains("python") || line.contains("pip ") {
        return Err("needs Python and the package");
    }
    if line.starts_with("bash ") {
        return Err("a CI script");
    }
    Ok(line.to_string())
}

/// The example `name`'s binary, built now. `cargo test --all-targets` compiles examples only
/// as test harnesses, so the binary the README runs (`examples/NAME`) exists after
/// `cargo build --example`, not after the test command on a clean target: the test builds it
/// with the cargo running it (a no-op when it is current), never trusting a stale copy.
fn example_binary(examples: &Path, name: &str) -> PathBuf {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(cargo)
        .args(["build", "--release", "--quiet", "--example", name])
        .current_dir(root())
        .status();
    assert!(
        status.is_ok_and(|s| s.success()),
        "cargo build --release --example {name} failed"
    );
    examples.join(name)
}

/// Lines of the docs that are not run here, and why: too slow for a test, a build, a node
/// that runs until stopped, or placeholders for the reader's own files.
fn docs_skip(line: &str) -> Option<&'static str> {
    if line.contains('<') || line.contains("out/mine.safetensors") {
        Some("placeholders for the reader's files, or what they make")
    } else if line.contains("quadruped-mc --episodes 200") {
        Some("minutes of simulation (the test suite runs smaller Monte Carlos)")
    } else if line.contains(" ros2 ") || line.contains("--features ros2") {
        Some("the ROS 2 node runs until stopped (tests/ros_node.rs tests it)")
    } else if line.starts_with("scripts/gpu_") {
        Some("the GPU bundle is a build, its check runs on the GPU machine")
    } else {
        None
    }
}

#[test]
fn every_readme_command_runs_as_written() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let lines = sh_lines(&readme);
    assert!(lines.len() >= 8, "README has too few commands: {lines:?}");
    run_all("README.md", &lines, 8);
}

#[test]
fn every_docs_command_runs_as_written() {
    let mut lines = Vec::new();
    let mut pages: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    pages.sort();
    for p in pages {
        let text = std::fs::read_to_string(&p).unwrap();
        for l in sh_lines(&text) {
            match docs_skip(&l) {
                Some(why) => eprintln!("skipped ({why}): {l}"),
                None => lines.push(l),
            }
        }
    }
    // Each page's outputs go under out/, made first as a reader following one page would.
    lines.insert(0, "mkdir -p out".to_string());
    run_all("docs/", &lines, 10);
}

/// Runs `lines` in order in one scratch folder; every one must exit 0.
fn run_all(source: &str, lines: &[String], at_least: usize) {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_rsnet"));
    let examples = bin.parent().unwrap().join("examples");
    let dir = tempfile::tempdir().unwrap();
    for d in ["assets", "data", "weights"] {
        std::os::unix::fs::symlink(root().join(d), dir.path().join(d)).unwrap();
    }
    let require_gpu = std::env::var("RSNET_REQUIRE_GPU").is_ok_and(|v| v == "1");
    let mut ran = 0;
    let mut failures = Vec::new();
    let mut built: Vec<String> = Vec::new();
    for line in lines {
        let cmd = match translate(line, &bin, &examples) {
            Ok(c) => c,
            Err(why) => {
                eprintln!("skipped ({why}): {line}");
                continue;
            }
        };
        if let Some(rest) = line.strip_prefix("cargo run --release --example ") {
            let name = rest.split(' ').next().unwrap_or(rest);
            if !built.iter().any(|b| b == name) {
                example_binary(&examples, name);
                built.push(name.to_string());
            }
        }
        let o = Command::new("sh")
            .arg("-c")
            .arg(&cmd)
            .current_dir(dir.path())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        if !o.status.success()
            && line.contains("--backend gpu")
            && stderr.contains("no GPU adapter")
            && !require_gpu
        {
            eprintln!("skipped (no GPU adapter here): {line}");
            continue;
        }
        ran += 1;
        if !o.status.success() {
            failures.push(format!(
                "{line}\n  exit {:?}\n  stderr: {}",
                o.status.code(),
                stderr
                    .lines()
                    .rev()
                    .take(5)
                    .collect::<Vec<_>>()
                    .join("\n          ")
            ));
        }
        assert!(!stderr.contains("panicked"), "{line}: {stderr}");
    }
    assert!(
        failures.is_empty(),
        "{source}: commands that do not run as written:\n{}",
        failures.join("\n")
    );
    assert!(ran >= at_least, "{source}: only {ran} commands ran");
}

#[test]
fn readme_lines_are_read_and_translated() {
    let text = "a\n```sh\n# note\ncargo run --release -- infer x.png \\\n  --json\nmkdir -p out\n```\n```\ncargo run --release -- not_sh\n```\n";
    let lines = sh_lines(text);
    assert_eq!(
        lines,
        vec!["cargo run --release -- infer x.png --json", "mkdir -p out"]
    );
    let (bin, ex) = (Path::new("/b/rsnet"), Path::new("/b/examples"));
    assert_eq!(
        translate(&lines[0], bin, ex).unwrap(),
        "'/b/rsnet' infer x.png --json"
    );
    assert_eq!(
        translate(
            "cargo run --release --example ros_bench_bag -- out/f.mcap 2",
            bin,
            ex
        )
        .unwrap(),
        "'/b/examples/ros_bench_bag' out/f.mcap 2"
    );
    assert!(translate("cargo test --release --all-targets", bin, ex).is_err());
    assert!(translate(".venv/bin/python -c 'import rsnet'", bin, ex).is_err());
}
