//! The `rsnet` binary as a user runs it: infer, convert, bench network, and bad inputs
//! (clear message, non-zero exit, never a panic).

mod common;

use common::data;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The binary without a bundled default: tests say which weights they want.
fn rsnet() -> Command {
    let mut c = common::rsnet_command();
    c.env("RSNET_WEIGHTS_DIR", "/nonexistent");
    c
}

fn run(c: &mut Command) -> (i32, String, String) {
    let o = c.output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

fn tiny_engine_file(dir: &Path) -> PathBuf {
    let mut gz =
        flate2::read::GzDecoder::new(std::fs::File::open(data("tiny_checkpoint.pth.gz")).unwrap());
    let mut bytes = Vec::new();
    gz.read_to_end(&mut bytes).unwrap();
    let pth = dir.join("tiny.pth");
    std::fs::write(&pth, bytes).unwrap();
    let out = dir.join("tiny.safetensors");
    let (code, stdout, stderr) = run(rsnet()
        .args(["convert"])
        .arg(&pth)
        .arg("-o")
        .arg(&out)
        .args(["--labels", "asphalt,grass,sand,tile", "--f16"]));
    assert_eq!(code, 0, "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(summary["input_size"], 64);
    assert_eq!(summary["terrain_classes"], 4);
    assert_eq!(summary["trained"], true);
    out
}

#[test]
fn infer_with_the_builtin_default_prints_an_untrained_spectrum() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stdout, stderr) = run(rsnet()
        .args(["infer", "--backend", "cpu", "--plot"])
        .arg(dir.path())
        .arg(data("preprocess_src.png"))
        .arg(data("preprocess_small_src.png")));
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("untrained"), "{stderr}");
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    for l in &lines {
        assert_eq!(l["backend"], "cpu");
        assert_eq!(l["trained"], false);
        let s = l["spectrum"].as_array().unwrap();
        assert_eq!(s.len(), 1550);
        assert!(s.iter().all(|v| v.as_f64().unwrap() >= 0.0), "final ReLU");
        assert!(s.iter().any(|v| v.as_f64().unwrap() > 0.0));
        assert!(l.get("terrain").is_none() && l.get("friction").is_none());
    }
    let pngs = std::fs::read_dir(dir.path()).unwrap().count();
    assert_eq!(pngs, 2);
}

#[test]
fn infer_uses_the_bundled_trained_default() {
    let (code, stdout, stderr) = run(Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["infer", "--backend", "cpu"])
        .arg(data("preprocess_src.png")));
    assert_eq!(code, 0, "{stderr}");
    assert!(!stderr.contains("untrained"), "{stderr}");
    let l: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(l["trained"], true);
    assert_eq!(l["spectrum"].as_array().unwrap().len(), 1550);
    let probs = l["terrain"]["probabilities"].as_object().unwrap();
    assert!(probs.len() >= 2, "the default has a terrain head");
    let mu = l["friction"].as_f64().unwrap();
    assert!((0.0..=1.5).contains(&mu), "{mu}");
}

#[test]
fn converted_checkpoint_runs_with_heads_and_labels() {
    let dir = tempfile::tempdir().unwrap();
    let w = tiny_engine_file(dir.path());
    let (code, stdout, stderr) = run(rsnet()
        .args(["infer", "--backend", "cpu", "--batch", "1", "--weights"])
        .arg(&w)
        .arg(data("preprocess_src.png")));
    assert_eq!(code, 0, "{stderr}");
    let l: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let label = l["terrain"]["label"].as_str().unwrap();
    assert!(["asphalt", "grass", "sand", "tile"].contains(&label));
    let probs = l["terrain"]["probabilities"].as_object().unwrap();
    let sum: f64 = probs.values().map(|v| v.as_f64().unwrap()).sum();
    assert!((sum - 1.0).abs() < 1e-5);
    assert!(
        probs[label].as_f64().unwrap()
            >= probs
                .values()
                .map(|v| v.as_f64().unwrap())
                .fold(0.0, f64::max)
                - 1e-12
    );
    assert!(l["friction"].as_f64().unwrap().is_finite());
    // The .pth itself is accepted directly too.
    let (code, stdout2, _) = run(rsnet()
        .args([
            "infer",
            "--backend",
            "cpu",
            "--labels",
            "asphalt,grass,sand,tile",
            "--weights",
        ])
        .arg(dir.path().join("tiny.pth"))
        .arg(data("preprocess_src.png")));
    assert_eq!(code, 0);
    let l2: serde_json::Value = serde_json::from_str(stdout2.trim()).unwrap();
    assert_eq!(l2["terrain"]["label"], l["terrain"]["label"]);
}

#[test]
fn bad_images_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("notes.png"), b"this is not an image").unwrap();
    // A PNG header that declares 100000 x 100000 pixels (a decompression bomb).
    let mut bomb = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(100_000u32.to_be_bytes());
    ihdr.extend(100_000u32.to_be_bytes());
    ihdr.extend([8, 2, 0, 0, 0]);
    bomb.extend(13u32.to_be_bytes());
    let crc = crc32(&ihdr);
    bomb.extend(&ihdr);
    bomb.extend(crc.to_be_bytes());
    for (kind, body) in [(&b"IDAT"[..], &[0x78u8, 0x9c][..]), (&b"IEND"[..], &[][..])] {
        let mut chunk = kind.to_vec();
        chunk.extend(body);
        bomb.extend((body.len() as u32).to_be_bytes());
        bomb.extend(&chunk);
        bomb.extend(crc32(&chunk).to_be_bytes());
    }
    std::fs::write(d.join("bomb.png"), &bomb).unwrap();
    let good = data("preprocess_src.png");
    for (file, expect) in [
        ("notes.png", "cannot read"),
        ("bomb.png", "refusing to decode"),
        ("missing.png", "No such file"),
    ] {
        let (code, stdout, stderr) = run(rsnet()
            .args(["infer", "--backend", "cpu"])
            .arg(d.join(file))
            .arg(&good));
        assert_eq!(code, 1, "{file}: {stderr}");
        assert!(
            stderr.contains(expect) && stderr.contains(file),
            "{file}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        // The good image in the same run is still processed.
        assert_eq!(stdout.lines().count(), 1, "{file}");
    }
}

#[test]
fn bad_weights_exit_nonzero_without_panicking() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.safetensors");
    std::fs::write(&bad, b"\x10\x00\x00\x00\x00\x00\x00\x00{\"a\":").unwrap();
    let (code, _, stderr) = run(rsnet()
        .args(["infer", "--weights"])
        .arg(&bad)
        .arg(data("preprocess_src.png")));
    assert_eq!(code, 1);
    assert!(
        stderr.contains("bad.safetensors") && !stderr.contains("panicked"),
        "{stderr}"
    );
    let (code, _, stderr) = run(rsnet()
        .args(["convert"])
        .arg(&bad)
        .args(["-o"])
        .arg(dir.path().join("o.safetensors")));
    assert_eq!(code, 1);
    assert!(
        !dir.path().join("o.safetensors").exists(),
        "no output on failure"
    );
    assert!(stderr.contains("error"), "{stderr}");
}

#[test]
fn bench_network_ends_with_a_json_line() {
    let (code, stdout, stderr) = run(rsnet().args([
        "bench",
        "network",
        "--backend",
        "cpu",
        "--batch",
        "2",
        "--iters",
        "1",
    ]));
    assert_eq!(code, 0, "{stderr}");
    let last: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(last["what"], "network");
    assert_eq!(last["backend"], "cpu");
    assert_eq!(last["batch"], 2);
    assert!(last["patches_per_s"].as_f64().unwrap() > 0.0);
    assert!(last["ms_per_batch"].as_f64().unwrap() > 0.0);
}

/// `rsnet` in the source tree with the bundled default weights (trained, with heads and OOD
/// statistics).
fn rsnet_bundled() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rsnet"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("RSNET_WEIGHTS_DIR");
    c
}

fn subset(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/test_subset/img")
        .join(name)
}

/// Significant digits of a JSON number token (`0.0123` → 3, `3.4139893e-7` → 8).
fn significant_digits(tok: &str) -> usize {
    let mantissa = tok.split(['e', 'E']).next().unwrap();
    let digits: String = mantissa.chars().filter(|c| c.is_ascii_digit()).collect();
    digits
        .trim_start_matches('0')
        .trim_end_matches('0')
        .len()
        .max(1)
}

#[test]
fn infer_summary_lines_agree_with_the_json_lines_written_to_output() {
    let dir = tempfile::tempdir().unwrap();
    let jsonl = dir.path().join("results.jsonl");
    let images = [subset("sand_0002.png"), subset("grass_0003.png")];
    let (code, stdout, stderr) = run(rsnet_bundled()
        .args(["infer", "--backend", "cpu", "--summary", "--output"])
        .arg(&jsonl)
        .args(&images));
    assert_eq!(code, 0, "{stderr}");
    // The file holds one JSON line per image; nothing else is left in the folder.
    let text = std::fs::read_to_string(&jsonl).unwrap();
    let recs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(recs.len(), 2);
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "no temporary file left"
    );
    // stdout: one human line per image, saying what the JSON says.
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 2, "{stdout}");
    for (line, rec) in lines.iter().zip(&recs) {
        assert!(!line.contains('{'), "a summary, not JSON: {line}");
        let image = rec["image"].as_str().unwrap();
        assert!(line.starts_with(&format!("{image}: ")), "{line}");
        let label = rec["terrain"]["label"].as_str().unwrap();
        let p = rec["terrain"]["probabilities"][label].as_f64().unwrap();
        assert!(line.contains(&format!("{label} (p {p:.2})")), "{line}");
        let mu = rec["friction"].as_f64().unwrap();
        assert!(line.contains(&format!("μ {mu:.2}")), "{line}");
        let ood = &rec["ood"];
        let score = ood["score"].as_f64().unwrap();
        assert!(line.contains(&format!("OOD {score:.2}")), "{line}");
        assert_eq!(
            line.contains("OUTLIER"),
            ood["outlier"].as_bool().unwrap(),
            "{line}"
        );
        let s: Vec<f64> = rec["spectrum"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let (lo, hi) = s
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
        assert!(
            line.contains(&format!("spectrum {lo:.3}–{hi:.3}")),
            "{line}"
        );
    }
    // --json puts the same lines on stdout.
    let (code, json_out, stderr) = run(rsnet_bundled()
        .args(["infer", "--backend", "cpu", "--json"])
        .args(&images));
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(json_out, text);
}

#[test]
fn infer_json_numbers_are_printed_as_f32() {
    let (code, stdout, stderr) = run(rsnet_bundled()
        .args(["infer", "--backend", "cpu"])
        .arg(subset("sand_0002.png")));
    assert_eq!(code, 0, "{stderr}");
    let line = stdout.trim();
    // An f32 needs at most 9 significant digits; widened to f64 first it printed 17.
    let body = line.split("\"spectrum\":[").nth(1).unwrap();
    let body = &body[..body.find(']').unwrap()];
    let toks: Vec<&str> = body.split(',').collect();
    assert_eq!(toks.len(), 1550);
    for t in toks {
        assert!(significant_digits(t) <= 9, "{t}");
        let v: f32 = t.parse().unwrap();
        assert!(v >= 0.0 && v.is_finite(), "{t}");
    }
    let friction = line.split("\"friction\":").nth(1).unwrap();
    let friction = &friction[..friction.find([',', '}']).unwrap()];
    assert!(significant_digits(friction) <= 9, "{friction}");
}

#[test]
fn usage_errors_exit_2_and_runtime_errors_exit_1() {
    let img = subset("sand_0002.png");
    for args in [
        vec!["infer"],
        vec!["infer", "--bogus", "x.png"],
        vec!["infer", "--batch", "0", "x.png"],
        vec!["infer", "--json", "--summary", img.to_str().unwrap()],
        vec!["plan", "--map", "m.yaml"],
        vec!["no-such-command"],
    ] {
        let (code, stdout, stderr) = run(rsnet_bundled().args(&args));
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(
            stdout.is_empty() && stderr.contains("error"),
            "{args:?}: {stderr}"
        );
    }
    let (code, _, stderr) = run(rsnet_bundled().args(["infer", "--backend", "cpu", "missing.png"]));
    assert_eq!(code, 1, "{stderr}");
    assert!(
        stderr.contains("rsnet: error:") && stderr.contains("missing.png"),
        "{stderr}"
    );
}

#[test]
fn wrong_label_count_says_how_many_classes_the_head_has() {
    let (code, stdout, stderr) = run(rsnet_bundled()
        .args(["infer", "--backend", "cpu"])
        .arg(subset("sand_0002.png")));
    assert_eq!(code, 0, "{stderr}");
    let rec: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let k = rec["terrain"]["probabilities"].as_object().unwrap().len();
    assert_ne!(k, 2);
    let (code, _, stderr) = run(rsnet_bundled()
        .args(["infer", "--backend", "cpu", "--labels", "a,b"])
        .arg(subset("sand_0002.png")));
    assert_eq!(code, 1, "{stderr}");
    assert!(
        stderr.contains("2 names") && stderr.contains(&format!("has {k} classes")),
        "{stderr}"
    );
}

fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// Whether `rsnet --backend gpu` can run here (an adapter, lavapipe included); without one
/// the GPU CLI tests skip, unless `RSNET_REQUIRE_GPU=1`.
fn gpu_available() -> bool {
    let ok = rsnet::gpu::GpuContext::shared().is_ok();
    if !ok && std::env::var("RSNET_REQUIRE_GPU").as_deref() == Ok("1") {
        panic!("RSNET_REQUIRE_GPU=1 but no GPU adapter");
    }
    ok
}

#[test]
fn gpu_memory_mb_caps_the_patches_per_pass() {
    // Out of range: a usage error naming the flag, before anything runs.
    for bad in ["0", "99999999999", "x"] {
        let (code, stdout, stderr) = run(rsnet().args([
            "bench",
            "network",
            "--backend",
            "cpu",
            "--gpu-memory-mb",
            bad,
        ]));
        assert_eq!(code, 2, "{bad}: {stderr}");
        assert!(
            stdout.is_empty() && stderr.contains("--gpu-memory-mb"),
            "{bad}: {stderr}"
        );
    }
    if !gpu_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let w = tiny_engine_file(dir.path());
    let bench = |mb: &str, env: Option<&str>| {
        let mut c = rsnet();
        c.args([
            "bench",
            "network",
            "--backend",
            "gpu",
            "--batch",
            "6",
            "--iters",
            "1",
        ])
        .arg("--weights")
        .arg(&w);
        if !mb.is_empty() {
            c.args(["--gpu-memory-mb", mb]);
        }
        if let Some(e) = env {
            c.env("RSNET_GPU_MEMORY_MB", e);
        }
        run(&mut c)
    };
    // 1 MiB cannot hold the weights: a runtime error saying what they need.
    let (code, _, stderr) = bench("1", None);
    assert_eq!(code, 1, "{stderr}");
    assert!(
        stderr.contains("rsnet: error:") && stderr.contains("budget"),
        "{stderr}"
    );
    let need: u64 = stderr
        .split("need ")
        .nth(1)
        .and_then(|t| t.split(" MiB").next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no 'need N MiB' in {stderr}"));
    let json = |stdout: &str| -> serde_json::Value {
        serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
    };
    // Unbounded (a budget of 1 TiB): one pass of 6.
    let (code, stdout, stderr) = bench("1048576", None);
    assert_eq!(code, 0, "{stderr}");
    let whole = json(&stdout);
    assert_eq!(whole["backend"], "gpu");
    assert_eq!(whole["passes_per_batch"], 1, "{whole}");
    // The weights and one patch, rounded up to MiB (+1): few patches a pass, several passes;
    // the flag wins over a generous environment variable.
    let tight = (need + 1).to_string();
    let (code, stdout, stderr) = bench(&tight, Some("1048576"));
    assert_eq!(code, 0, "{stderr}");
    let capped = json(&stdout);
    let per_pass = capped["max_patches_per_pass"].as_u64().unwrap();
    let passes = capped["passes_per_batch"].as_u64().unwrap();
    eprintln!("--gpu-memory-mb {tight}: {per_pass} patches a pass, {passes} passes");
    assert!(per_pass < 6 && passes > 1, "{capped}");
    assert_eq!(passes, 6u64.div_ceil(per_pass), "{capped}");
    // The environment alone applies when the flag is absent.
    let (code, stdout, stderr) = bench("", Some(&tight));
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(json(&stdout)["passes_per_batch"], passes, "{stdout}");
}
