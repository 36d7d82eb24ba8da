//! The whole network in bf16 (AMX, else AVX-512 BF16): the spectrum within [`SPECTRUM_TOL`] × max|ref|
//! of the PyTorch f32 goldens at 64² (with heads) and 224², and the terrain label equal to
//! the f32 path's on ≥ 99 % of the committed test-subset patches. On a CPU with neither bf16
//! instruction set the tests say they were not run, and bf16 must be a clear error.

mod common;

use common::{check, golden_bytes, tensor};
use rsnet::cpu::{Bf16Kernel, CpuNet, Precision, Workspace};
use rsnet::engine::{BackendChoice, Engine};
use rsnet::finetune::{predict, Dataset};
use rsnet::model::fold::Folded;
use rsnet::model::{HeadSpec, Params};
use safetensors::SafeTensors;
use std::path::Path;

/// Spectrum tolerance × max|ref|: the target. Measured on AVX-512 BF16 (2026-12-21)
/// 8.0e-3 (64²) and 7.8e-3 (224²) against PyTorch, with the layers on the direct path to
/// the spectrum (transition, last dense layer, reduce convs, fc1, fc2) at f32 accuracy and
/// the stem in plain bf16 (`CpuNet::use_bf16`); all layers in bf16 (the stem split) it was
/// 1.51e-2 and 1.26e-2 (1.17e-2 and 1.29e-2 on AMX, whose sums run in another order). The
/// figure moves by ±20 % with any change of the roundings before it: over 16 inputs
/// perturbed by ±2 % around each golden's, the mean is 7.5e-3 (64²) and 8.3e-3 (224²), the
/// largest 9.3e-3 and 1.0e-2.
const SPECTRUM_TOL: f32 = 1e-2;
/// Spectrum tolerance × max|ref| of bf16 against f32 on the bundled default over the test
/// subset. Measured 2.59e-2 (2026-12-21, AVX-512 BF16, the direct path at f32 accuracy and
/// the stem plain; 3.48e-2 with every layer in bf16 and the stem split, 2.27e-2 with the
/// direct path at f32 accuracy and the stem split): the trained default is more sensitive to
/// its features' rounding than the seeded goldens' random heads (its block 1 in f32 alone
/// brings it to 7.6e-3). Held near what is reached so that a regression fails.
const SUBSET_SPECTRUM_TOL: f32 = 3.2e-2;
/// Head outputs (softmax probabilities, the friction scalar) × max|ref|.
const HEAD_TOL: f32 = 5e-2;

fn bf16_here(what: &str) -> bool {
    match Bf16Kernel::detect() {
        Some(k) => {
            eprintln!("{what}: bf16 kernel {}", k.name());
            true
        }
        None => {
            eprintln!("NOT RUN: {what}: this CPU has neither AMX nor AVX-512 BF16");
            let e =
                CpuNet::with_precision(&Folded::new(&common::golden64_params()), Precision::Bf16)
                    .err()
                    .expect("bf16 without a kernel must be an error");
            assert!(e.to_string().contains("--precision bf16"), "{e}");
            false
        }
    }
}

#[test]
fn bf16_matches_pytorch_at_64_with_heads() {
    if !bf16_here("golden_64") {
        return;
    }
    let bytes = golden_bytes("golden_64.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let net =
        CpuNet::with_precision(&Folded::new(&common::golden64_params()), Precision::Bf16).unwrap();
    let out = net.forward(&mut Workspace::default(), &tensor(&st, "input"), 2, None);
    check(
        "spectrum",
        &out.spectrum,
        &tensor(&st, "spectrum"),
        SPECTRUM_TOL,
    );
    check(
        "terrain_probs",
        out.terrain_probs.as_ref().unwrap(),
        &tensor(&st, "terrain_probs"),
        HEAD_TOL,
    );
    check(
        "friction",
        out.friction.as_ref().unwrap(),
        &tensor(&st, "friction"),
        HEAD_TOL,
    );
    // Not the f32 answer: bf16 really ran (its rounding shows).
    let f32_net = CpuNet::new(&Folded::new(&common::golden64_params()));
    let f = f32_net.forward(&mut Workspace::default(), &tensor(&st, "input"), 2, None);
    assert_ne!(f.spectrum, out.spectrum);
}

#[test]
fn bf16_matches_pytorch_at_224() {
    if !bf16_here("golden_224") {
        return;
    }
    let bytes = golden_bytes("golden_224.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let p = Params::seeded(1234, 224, HeadSpec::default()).unwrap();
    let net = CpuNet::with_precision(&Folded::new(&p), Precision::Bf16).unwrap();
    let out = net.forward(&mut Workspace::default(), &tensor(&st, "input"), 1, None);
    check(
        "spectrum",
        &out.spectrum,
        &tensor(&st, "spectrum"),
        SPECTRUM_TOL,
    );
}

#[test]
fn bf16_terrain_labels_match_f32_on_the_test_subset() {
    if !bf16_here("test_subset") {
        return;
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/test_subset");
    let ds = Dataset::open(&dir).unwrap();
    let idx: Vec<usize> = (0..ds.len()).collect();
    let w = rsnet::weights::load_default().unwrap();
    let mut f32e = Engine::with_precision(w.clone(), BackendChoice::Cpu, Precision::F32).unwrap();
    let mut bf16e = Engine::with_precision(w, BackendChoice::Cpu, Precision::Bf16).unwrap();
    assert_eq!(bf16e.precision(), Precision::Bf16);
    let a = predict(&mut f32e, &ds, &idx, 16, None).unwrap();
    let b = predict(&mut bf16e, &ds, &idx, 16, None).unwrap();
    let (pa, pb) = (a.probs.unwrap(), b.probs.unwrap());
    let argmax = |p: &[f32]| (0..p.len()).max_by(|&i, &j| p[i].total_cmp(&p[j])).unwrap();
    let same = (0..ds.len())
        .filter(|&i| argmax(&pa[i * a.k..(i + 1) * a.k]) == argmax(&pb[i * b.k..(i + 1) * b.k]))
        .count();
    let frac = same as f64 / ds.len() as f64;
    eprintln!(
        "terrain label agreement bf16 vs f32: {same}/{} = {frac:.3}",
        ds.len()
    );
    eprintln!(
        "subset spectra bf16 vs f32: {:.2e} x max|ref|",
        common::max_rel_err(&b.spectra, &a.spectra)
    );
    assert!(ds.len() >= 40);
    assert!(frac >= 0.99, "{same}/{} labels agree", ds.len());
    check(
        "subset spectra bf16 vs f32",
        &b.spectra,
        &a.spectra,
        SUBSET_SPECTRUM_TOL,
    );
}

/// `rsnet eval --precision bf16` reports what bf16 costs against the f32 path on the
/// scored rows (the val split: 48 of the subset's patches): the share of equal terrain
/// classes and the spectrum's largest error, within the targets the library test above
/// asserts.
#[test]
fn eval_bf16_reports_agreement_with_f32() {
    if !bf16_here("eval --precision bf16") {
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .current_dir(root)
        .args([
            "eval",
            "data/test_subset",
            "--backend",
            "cpu",
            "--precision",
            "bf16",
        ])
        .args(["--json", "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8(o.stdout).unwrap();
    let got: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let g = &got["rsnet"];
    assert_eq!(g["precision"], "bf16");
    let v = &g["vs_f32"];
    assert_eq!(v["n"], g["n"]);
    let (agree, err) = (
        v["label_agreement"].as_f64().unwrap(),
        v["spectrum_max_err_rel"].as_f64().unwrap(),
    );
    eprintln!("eval --precision bf16 vs f32: labels {agree:.3}, spectrum {err:.2e} x max|f32|");
    assert!(agree >= 0.99, "label agreement {agree}");
    // Not zero: a bf16 run that silently ran f32 would report 0.
    assert!(
        err > 0.0 && err <= SUBSET_SPECTRUM_TOL as f64,
        "spectrum error {err}"
    );
}

/// The stem runs on the bf16 kernel in plain bf16 (`STEM_SPLIT` in src/cpu/net.rs): its
/// output (after the max pool) is its input's and weights' rounding away from the f32
/// path's on the 224² golden input, within 1e-2 × max|ref| (each product is within 2⁻⁸ of
/// f32's) but not at f32 accuracy, so the test sees which stem ran; x_8 rounds more after it.
#[test]
fn bf16_stem_rounds_like_plain_bf16() {
    if !bf16_here("stem") {
        return;
    }
    let bytes = golden_bytes("golden_224.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let p = Params::seeded(1234, 224, HeadSpec::default()).unwrap();
    let f = Folded::new(&p);
    let input = tensor(&st, "input");
    let (mut t32, mut t16) = (rsnet::cpu::Taps::default(), rsnet::cpu::Taps::default());
    CpuNet::new(&f).forward(&mut Workspace::default(), &input, 1, Some(&mut t32));
    CpuNet::with_precision(&f, Precision::Bf16)
        .unwrap()
        .forward(&mut Workspace::default(), &input, 1, Some(&mut t16));
    let e = common::max_rel_err(&t16.stem, &t32.stem);
    eprintln!("stem bf16 vs f32: {e:.2e} x max|ref|");
    assert!(e <= 1e-2 && e > 1e-4, "stem bf16 vs f32: {e:.2e}");
    assert!(common::max_rel_err(&t16.x8, &t32.x8) > 1e-4);
}

#[test]
fn bf16_on_the_gpu_backend_is_an_error() {
    let w = rsnet::weights::load_default().unwrap();
    let e = Engine::with_precision(w, BackendChoice::Gpu, Precision::Bf16)
        .err()
        .expect("bf16 is CPU only");
    assert!(e.to_string().contains("CPU only"), "{e}");
}

/// `bench network --profile`: every family timed in f32 (and bf16 where it runs), and the
/// multiply-adds it counts add up to the network's 4.10 GFLOP a patch, less the 3/4 of the
/// transition's 1×1 conv the CPU path skips by pooling first (pool and 1×1 conv commute).
#[test]
fn bench_profile_counts_the_network_flops() {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .args([
            "bench",
            "network",
            "--backend",
            "cpu",
            "--batch",
            "2",
            "--iters",
            "1",
        ])
        .arg("--profile")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert!(
        stdout.contains("dense 3x3") && stdout.contains("total"),
        "{stdout}"
    );
    let j: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    use rsnet::model::config::{BLOCK1_CH, TRANS1_CH};
    // the bundled default's side (the benchmark runs it), and its heads: 1550→512→128→K, a
    // few MFLOP a patch that the profile counts and flops_per_patch (the trunk) does not; at
    // 64² they are 0.5 % of the work
    let w = rsnet::weights::load_default().unwrap();
    let shapes = Params::seeded(0, w.meta.input_size, HeadSpec::default())
        .unwrap()
        .shapes();
    let k = w.meta.labels.as_ref().map_or(0, |l| l.len());
    let head = |k: usize| 2.0 * (1550 * 512 + 512 * 128 + 128 * k) as f64;
    let heads = if k > 0 { head(k) } else { 0.0 } + head(1);
    let pooled_first = 0.75 * 2.0 * (BLOCK1_CH * TRANS1_CH * shapes.stem * shapes.stem) as f64;
    let want = (shapes.flops_per_patch() - pooled_first + heads) * 2.0;
    let mut precisions = vec!["f32"];
    if Bf16Kernel::detect().is_some() {
        precisions.push("bf16");
    }
    for p in precisions {
        let fams = j["profile"][p].as_object().expect("profile per precision");
        assert_eq!(fams.len(), 8);
        let mut flops = 0.0;
        for (name, f) in fams {
            let ms = f["ms"].as_f64().unwrap();
            assert!(ms > 0.0, "{p} {name}: {ms} ms");
            flops += f["gflop_per_s"].as_f64().unwrap_or(0.0) * 1e9 * ms / 1e3;
        }
        assert!(
            (flops / want - 1.0).abs() < 0.01,
            "{p}: counted {flops:.3e} flops, the network has {want:.3e}"
        );
    }
}
