//! The CPU path against PyTorch goldens (python/make_goldens.py): every stage of the
//! network within 1e-4 × max|ref|, at the reduced 64² size with both heads and at 224².

use rsnet::cpu::{CpuNet, Taps, Workspace};
use rsnet::model::fold::Folded;
use rsnet::model::{HeadSpec, Params};
use safetensors::SafeTensors;

fn load(name: &str) -> (Vec<u8>, String) {
    let path = format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
    (std::fs::read(&path).unwrap(), path)
}

fn tensor(st: &SafeTensors, name: &str) -> Vec<f32> {
    let t = st.tensor(name).unwrap();
    bytemuck::pod_collect_to_vec::<u8, f32>(t.data())
}

fn check(name: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{name}: length");
    let max_ref = want.iter().fold(0f32, |m, x| m.max(x.abs()));
    let err = got
        .iter()
        .zip(want)
        .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    eprintln!(
        "{name}: max|ref| {max_ref:.4} max err {err:.3e} ({:.2e} rel)",
        err / max_ref
    );
    assert!(
        err <= 1e-4 * max_ref,
        "{name}: max abs error {err} > 1e-4 × {max_ref}"
    );
}

#[test]
fn cpu_matches_pytorch_at_64_with_heads() {
    let (bytes, _) = load("golden_64.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let p = Params::seeded(
        1234,
        64,
        HeadSpec {
            terrain: Some(4),
            friction: true,
        },
    )
    .unwrap();
    let net = CpuNet::new(&Folded::new(&p));
    let mut ws = Workspace::default();
    let mut taps = Taps::default();
    let input = tensor(&st, "input");
    let out = net.forward(&mut ws, &input, 2, Some(&mut taps));
    let per = |v: &[f32], n: usize| v[..v.len() / n].to_vec();
    check("stem", &taps.stem, &per(&tensor(&st, "stem"), 2));
    check("x8", &taps.x8, &per(&tensor(&st, "x8"), 2));
    check("xf", &taps.xf, &per(&tensor(&st, "xf"), 2));
    check("spectrum", &out.spectrum, &tensor(&st, "spectrum"));
    check(
        "terrain_probs",
        out.terrain_probs.as_ref().unwrap(),
        &tensor(&st, "terrain_probs"),
    );
    check(
        "friction",
        out.friction.as_ref().unwrap(),
        &tensor(&st, "friction"),
    );
    // A second call reuses the workspace and must give the same answer.
    let again = net.forward(&mut ws, &input, 2, None);
    assert_eq!(again.spectrum, out.spectrum);
}

#[test]
fn cpu_matches_pytorch_at_224() {
    let (bytes, _) = load("golden_224.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let p = Params::seeded(1234, 224, HeadSpec::default()).unwrap();
    let net = CpuNet::new(&Folded::new(&p));
    let mut ws = Workspace::default();
    let mut taps = Taps::default();
    let out = net.forward(&mut ws, &tensor(&st, "input"), 1, Some(&mut taps));
    check("stem", &taps.stem, &tensor(&st, "stem"));
    check("x8", &taps.x8, &tensor(&st, "x8"));
    check("xf", &taps.xf, &tensor(&st, "xf"));
    check("spectrum", &out.spectrum, &tensor(&st, "spectrum"));
}
