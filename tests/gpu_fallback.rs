//! Backend choice and fallback: `auto` without an adapter runs on the CPU and says why;
//! `gpu` without one is a clear error; a device lost mid-run is redone on the CPU under
//! `auto` (the outputs say "cpu" and why) and is an `Error::Gpu` under `gpu`.

mod common;

use rsnet::engine::{Backend, BackendChoice, Engine};
use rsnet::gpu::{FailureKind, GpuContext, GpuFailure};
use rsnet::model::{HeadSpec, Params};
use rsnet::Error;
use std::sync::Arc;

fn weights() -> rsnet::weights::Weights {
    let mut w = rsnet::weights::seeded(9, 64).unwrap();
    w.params = Params::seeded(
        9,
        64,
        HeadSpec {
            terrain: Some(3),
            friction: true,
        },
    )
    .unwrap();
    w
}

fn input(batch: usize) -> Vec<f32> {
    (0..batch * 3 * 64 * 64)
        .map(|i| ((i * 7919) % 200) as f32 / 100.0 - 1.0)
        .collect()
}

fn no_adapter() -> rsnet::Result<Arc<GpuContext>> {
    Err(Error::Gpu(GpuFailure::new(
        FailureKind::Unavailable,
        "no GPU adapter found (test)",
    )))
}

#[test]
fn auto_without_an_adapter_uses_the_cpu_and_says_why() {
    let mut e = Engine::with_gpu_context(weights(), BackendChoice::Auto, no_adapter()).unwrap();
    assert_eq!(e.backend(), Backend::Cpu);
    let note = e.note().unwrap();
    assert!(
        note.starts_with("GPU: none usable — no GPU adapter found"),
        "{note}"
    );
    let out = e.run_tensor(&input(2), 2).unwrap();
    assert_eq!(out.backend.name(), "cpu");
}

#[test]
fn gpu_without_an_adapter_is_a_clear_error() {
    let err = Engine::with_gpu_context(weights(), BackendChoice::Gpu, no_adapter())
        .err()
        .expect("must fail");
    let msg = err.to_string();
    assert!(matches!(err, Error::Gpu(_)), "{msg}");
    assert!(
        msg.contains("GPU backend was requested") && msg.contains("no GPU adapter"),
        "{msg}"
    );
    assert_eq!(err.gpu_kind(), Some(FailureKind::Unavailable));
    assert!(!msg.contains("--"), "the library names a CLI flag: {msg}");
}

#[test]
fn auto_picks_the_gpu_when_there_is_one() {
    let Some(ctx) = common::gpu() else { return };
    let mut e = Engine::with_gpu_context(weights(), BackendChoice::Auto, Ok(ctx)).unwrap();
    assert_eq!(e.backend(), Backend::Gpu);
    assert!(e.note().unwrap().starts_with("on "));
    let out = e.run_tensor(&input(1), 1).unwrap();
    assert_eq!(out.backend, Backend::Gpu);
    let st = e.gpu_stats().unwrap();
    assert_eq!(st.dispatches_per_pass, 51); // 43 layers + x_f statistics + 2 heads × 3 + softmax
    assert_eq!(st.passes, 1);
}

#[test]
fn device_lost_mid_run_falls_back_under_auto_and_errors_under_gpu() {
    if common::gpu().is_none() {
        return;
    }
    // A private device (not the shared one other tests use), destroyed after a first run.
    let ctx = Arc::new(GpuContext::new().unwrap());
    let x = input(2);
    let mut auto =
        Engine::with_gpu_context(weights(), BackendChoice::Auto, Ok(ctx.clone())).unwrap();
    let mut forced =
        Engine::with_gpu_context(weights(), BackendChoice::Gpu, Ok(ctx.clone())).unwrap();
    let before = auto.run_tensor(&x, 2).unwrap();
    assert_eq!(before.backend, Backend::Gpu);
    ctx.device.destroy();

    let err = forced.run_tensor(&x, 2).expect_err("gpu must fail");
    assert_eq!(err.gpu_kind(), Some(FailureKind::DeviceLost), "{err}");
    eprintln!("--backend gpu after destroy: {err}");

    let after = auto.run_tensor(&x, 2).unwrap();
    assert_eq!(after.backend, Backend::Cpu);
    let note = after.note.as_deref().unwrap();
    eprintln!("--backend auto after destroy: {note}");
    assert!(
        note.contains("GPU failed") && note.contains("CPU"),
        "{note}"
    );
    assert_eq!(auto.backend(), Backend::Cpu);
    // The CPU redo gives the same answer the GPU gave.
    let m = before.raw.spectrum.iter().fold(0f32, |m, v| m.max(v.abs()));
    for (a, b) in after.raw.spectrum.iter().zip(&before.raw.spectrum) {
        assert!((a - b).abs() <= 1e-3 * m);
    }
    // The same label where the top two classes are further apart than rounding (and fast
    // math) can move them: the probabilities agree to 1e-3 (docs/gpu.md).
    let p = before.terrain_probs(0).unwrap();
    let mut sorted = p.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    if sorted[0] - sorted[1] > 2e-3 {
        assert_eq!(after.terrain_class(0), before.terrain_class(0));
    }
    for (a, b) in after.terrain_probs(0).unwrap().iter().zip(p) {
        assert!((a - b).abs() <= 1e-3, "{a} vs {b}");
    }
}

#[test]
fn a_gpu_engine_packs_no_cpu_copy_of_the_weights_until_it_falls_back() {
    let Some(ctx) = common::gpu() else { return };
    let cpu = Engine::with_gpu_context(weights(), BackendChoice::Cpu, no_adapter()).unwrap();
    let packed = cpu.cpu_weight_bytes();
    assert!(packed > 1 << 20, "{packed}");
    let gpu = Engine::with_gpu_context(weights(), BackendChoice::Gpu, Ok(ctx)).unwrap();
    assert_eq!(gpu.cpu_weight_bytes(), 0);
    // At the bundled 224² network the CPU copy is what a GPU engine saves.
    let big = rsnet::weights::seeded(9, 224).unwrap();
    let e224 = Engine::with_gpu_context(big, BackendChoice::Cpu, no_adapter()).unwrap();
    eprintln!(
        "CPU-packed weights: {} bytes at 64², {} bytes at 224² (not held by a GPU engine)",
        packed,
        e224.cpu_weight_bytes()
    );
}
