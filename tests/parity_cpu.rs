//! The CPU path against PyTorch goldens (python/make_goldens.py): every stage of the
//! network within 1e-4 × max|ref|, at the reduced 64² size with both heads and at 224².

mod common;

use common::{check, golden_bytes, tensor};
use rsnet::cpu::{CpuNet, Taps, Workspace};
use rsnet::model::fold::Folded;
use rsnet::model::{HeadSpec, Params};
use safetensors::SafeTensors;

/// Per-channel mean and population std of an NCHW tensor's images (what the OOD score reads),
/// computed here in f64 from the PyTorch golden.
fn channel_stats(x: &[f32], channels: usize) -> Vec<f32> {
    let px = x.len() / channels;
    let mut out = vec![0.0; 2 * channels];
    for c in 0..channels {
        let v = &x[c * px..(c + 1) * px];
        let m = v.iter().map(|&a| a as f64).sum::<f64>() / px as f64;
        let var = v.iter().map(|&a| (a as f64 - m).powi(2)).sum::<f64>() / px as f64;
        out[c] = m as f32;
        out[channels + c] = var.sqrt() as f32;
    }
    out
}

#[test]
fn cpu_matches_pytorch_at_64_with_heads() {
    let bytes = golden_bytes("golden_64.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let p = common::golden64_params();
    let net = CpuNet::new(&Folded::new(&p));
    let mut ws = Workspace::default();
    let mut taps = Taps::default();
    let input = tensor(&st, "input");
    let out = net.forward(&mut ws, &input, 2, Some(&mut taps));
    let first = |v: Vec<f32>| v[..v.len() / 2].to_vec();
    check("stem", &taps.stem, &first(tensor(&st, "stem")), 1e-4);
    check("x8", &taps.x8, &first(tensor(&st, "x8")), 1e-4);
    check("xf", &taps.xf, &first(tensor(&st, "xf")), 1e-4);
    let xf = tensor(&st, "xf");
    let half = xf.len() / 2;
    let want: Vec<f32> = [&xf[..half], &xf[half..]]
        .iter()
        .flat_map(|img| channel_stats(img, 160))
        .collect();
    check("xf_stats", &out.xf_stats, &want, 1e-4);
    check("spectrum", &out.spectrum, &tensor(&st, "spectrum"), 1e-4);
    check(
        "terrain_probs",
        out.terrain_probs.as_ref().unwrap(),
        &tensor(&st, "terrain_probs"),
        1e-4,
    );
    check(
        "friction",
        out.friction.as_ref().unwrap(),
        &tensor(&st, "friction"),
        1e-4,
    );
    // A second call reuses the workspace and must give the same answer.
    let again = net.forward(&mut ws, &input, 2, None);
    assert_eq!(again.spectrum, out.spectrum);
}

#[test]
fn cpu_matches_pytorch_at_224() {
    let bytes = golden_bytes("golden_224.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let p = Params::seeded(1234, 224, HeadSpec::default()).unwrap();
    let net = CpuNet::new(&Folded::new(&p));
    let mut taps = Taps::default();
    let out = net.forward(
        &mut Workspace::default(),
        &tensor(&st, "input"),
        1,
        Some(&mut taps),
    );
    check("stem", &taps.stem, &tensor(&st, "stem"), 1e-4);
    check("x8", &taps.x8, &tensor(&st, "x8"), 1e-4);
    check("xf", &taps.xf, &tensor(&st, "xf"), 1e-4);
    check(
        "xf_stats",
        &out.xf_stats,
        &channel_stats(&tensor(&st, "xf"), 160),
        1e-4,
    );
    check("spectrum", &out.spectrum, &tensor(&st, "spectrum"), 1e-4);
}
