//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod bags;

use rsnet::gpu::GpuContext;
use std::sync::Arc;

/// The GPU context for GPU tests. Without an adapter the test is skipped (returns `None`)
/// unless `RSNET_REQUIRE_GPU=1` (as CI sets), where it fails.
pub fn gpu() -> Option<Arc<GpuContext>> {
    match GpuContext::shared() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            if std::env::var("RSNET_REQUIRE_GPU")
                .map(|v| v == "1")
                .unwrap_or(false)
            {
                panic!("RSNET_REQUIRE_GPU=1 but no GPU is usable: {e}");
            }
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}

/// A file under tests/data: of the source tree `CARGO_MANIFEST_DIR` names at run time (cargo
/// sets it; a prebuilt test binary run elsewhere, as scripts/gpu_check.sh does, is given
/// it), else of the tree the binary was built from.
pub fn data(name: &str) -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| env!("CARGO_MANIFEST_DIR").into())
        .join("tests/data")
        .join(name)
}

/// The bytes of a golden safetensors file (parse with `SafeTensors::deserialize`).
pub fn golden_bytes(name: &str) -> Vec<u8> {
    std::fs::read(data(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// An f32 tensor of a golden file.
pub fn tensor(st: &safetensors::SafeTensors, name: &str) -> Vec<f32> {
    bytemuck::pod_collect_to_vec::<u8, f32>(
        st.tensor(name)
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .data(),
    )
}

/// Largest absolute error relative to the largest reference magnitude.
pub fn max_rel_err(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len(), "lengths differ");
    let m = want.iter().fold(0f32, |a, b| a.max(b.abs()));
    got.iter()
        .zip(want)
        .fold(0f32, |a, (x, y)| a.max((x - y).abs()))
        / m
}

/// Asserts `max|got − want| ≤ tol · max|want|`, printing the figure.
pub fn check(name: &str, got: &[f32], want: &[f32], tol: f32) {
    let e = max_rel_err(got, want);
    eprintln!("{name}: max abs error {e:.2e} × max|ref|");
    assert!(e <= tol, "{name}: max abs error {e} × max|ref| > {tol}");
}

/// The parameters `golden_64.safetensors` was computed with (python/make_goldens.py): seeded-v1
/// seed 1234, input 64, a 4-class terrain head and a friction head.
pub fn golden64_params() -> rsnet::model::Params {
    rsnet::model::Params::seeded(
        1234,
        64,
        rsnet::model::HeadSpec {
            terrain: Some(4),
            friction: true,
        },
    )
    .unwrap()
}

/// The committed test subset's patches of `class` (by the index's class column), in index
/// order.
pub fn subset_patches(class: &str) -> Vec<std::path::PathBuf> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/test_subset");
    let idx = std::fs::read_to_string(root.join("index.csv")).unwrap();
    idx.lines()
        .skip(1)
        .filter(|l| l.split(',').nth(1) == Some(class))
        .map(|l| root.join(l.split(',').next().unwrap()))
        .collect()
}

/// The repository root (where the committed data and assets are).
pub fn root() -> &'static std::path::Path {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The `rsnet` binary of this build, run from the repository root.
pub fn rsnet_command() -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_rsnet"));
    c.current_dir(root());
    c
}

/// Runs `rsnet ARGS` from the repository root.
pub fn rsnet(args: &[&str]) -> std::process::Output {
    rsnet_command().args(args).output().unwrap()
}

/// Runs `rsnet ARGS`: exit code (-1 for a signal), stdout, stderr.
pub fn rsnet_status(args: &[&str]) -> (i32, String, String) {
    let o = rsnet(args);
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

/// The first validation patch of `class` in the committed test subset.
pub fn patch(class: &str) -> std::path::PathBuf {
    subset_patches(class)
        .into_iter()
        .next()
        .unwrap_or_else(|| panic!("no {class} row"))
}
