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

/// Batches run an image per thread (each thread on its own workspace), with any remainder
/// split per layer: every image's outputs and image 0's taps must be bit for bit those of
/// the image run alone (the same sums in the same order, whichever thread runs them), on
/// pools of 1, 2 and 3 threads and batches that leave a remainder, in f32 and in bf16
/// where this CPU has a bf16 kernel.
#[test]
fn batches_by_image_equal_images_alone() {
    use rsnet::cpu::{Bf16Kernel, Precision};
    let p = common::golden64_params();
    let f = Folded::new(&p);
    let side = CpuNet::new(&f).shapes().input;
    let img = 3 * side * side;
    let batch = 5;
    let input: Vec<f32> = (0..batch * img)
        .map(|i| ((i * 2654435761usize) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    let mut precisions = vec![Precision::F32];
    if Bf16Kernel::detect().is_some() {
        precisions.push(Precision::Bf16);
    }
    for prec in precisions {
        let net = CpuNet::with_precision(&f, prec).unwrap();
        let mut alone = Vec::new();
        let mut taps0 = Taps::default();
        let mut ws = Workspace::default();
        for n in 0..batch {
            let t = (n == 0).then_some(&mut taps0);
            alone.push(net.forward(&mut ws, &input[n * img..(n + 1) * img], 1, t));
        }
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for b in [2, batch] {
                let mut taps = Taps::default();
                let out = pool.install(|| {
                    net.forward(
                        &mut Workspace::default(),
                        &input[..b * img],
                        b,
                        Some(&mut taps),
                    )
                });
                let what = format!("{prec:?}, {threads} threads, batch {b}");
                assert_eq!(taps.stem, taps0.stem, "{what}: stem tap");
                assert_eq!(taps.xf, taps0.xf, "{what}: xf tap");
                for (n, a) in alone.iter().take(b).enumerate() {
                    let k = a.spectrum.len();
                    assert_eq!(
                        out.spectrum[n * k..(n + 1) * k],
                        a.spectrum[..],
                        "{what}: image {n}"
                    );
                    let k = a.xf_stats.len();
                    assert_eq!(
                        out.xf_stats[n * k..(n + 1) * k],
                        a.xf_stats[..],
                        "{what}: image {n} stats"
                    );
                    let k = a.friction.as_ref().unwrap().len();
                    assert_eq!(
                        out.friction.as_ref().unwrap()[n * k..(n + 1) * k],
                        a.friction.as_ref().unwrap()[..],
                        "{what}: image {n} friction"
                    );
                }
            }
        }
    }
}
