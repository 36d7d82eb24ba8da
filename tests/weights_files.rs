//! Weights files: a real torch.save checkpoint (wrapped, prefixed, f16, with unused keys),
//! conversion to the engine's file and back, and every kind of bad file.

mod common;

use common::{data, golden_bytes, max_rel_err, tensor as t};
use rsnet::cpu::{CpuNet, Workspace};
use rsnet::model::fold::Folded;
use rsnet::model::params::{expected_tensors, seeded_tensor};
use rsnet::model::HeadSpec;
use rsnet::weights;
use safetensors::SafeTensors;
use std::io::Read;
use std::path::{Path, PathBuf};

const LABELS: [&str; 4] = ["asphalt", "grass", "sand", "tile"];

/// The committed checkpoint is gzipped; unpack it into `dir`.
fn tiny_pth(dir: &Path) -> PathBuf {
    let mut gz =
        flate2::read::GzDecoder::new(std::fs::File::open(data("tiny_checkpoint.pth.gz")).unwrap());
    let mut bytes = Vec::new();
    gz.read_to_end(&mut bytes).unwrap();
    let p = dir.join("tiny_checkpoint.pth");
    std::fs::write(&p, bytes).unwrap();
    p
}

fn labels() -> Vec<String> {
    LABELS.iter().map(|s| s.to_string()).collect()
}

#[test]
fn torch_checkpoint_loads_with_exact_values_and_matches_pytorch() {
    let dir = tempfile::tempdir().unwrap();
    let pth = tiny_pth(dir.path());
    let w = weights::load(&pth, Some(labels())).unwrap();
    assert_eq!(w.params.input_size, 64, "fc1 fits 64² input");
    assert_eq!(
        w.params.heads(),
        HeadSpec {
            terrain: Some(4),
            friction: true
        }
    );
    // Every tensor is the seeded value rounded to f16 (the checkpoint stores f16).
    let named = w.params.to_named();
    for (k, shape, vals) in &named {
        let want = seeded_tensor(1234, k, shape);
        for (i, (a, b)) in vals.iter().zip(&want).enumerate() {
            assert_eq!(*a, half::f16::from_f32(*b).to_f32(), "{k}[{i}]");
        }
    }
    assert_eq!(
        named.len(),
        expected_tensors(64, w.params.heads()).unwrap().len()
    );
    // And the network output matches PyTorch's on those weights.
    let bytes = golden_bytes("golden_tiny_pth.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let net = CpuNet::new(&Folded::new(&w.params));
    let out = net.forward(&mut Workspace::default(), &t(&st, "input"), 2, None);
    assert!(max_rel_err(&out.spectrum, &t(&st, "spectrum")) <= 1e-4);
    assert!(
        max_rel_err(
            out.terrain_probs.as_ref().unwrap(),
            &t(&st, "terrain_probs")
        ) <= 1e-4
    );
    assert!(max_rel_err(out.friction.as_ref().unwrap(), &t(&st, "friction")) <= 1e-4);
}

#[test]
fn convert_round_trips_in_f32_and_f16() {
    let dir = tempfile::tempdir().unwrap();
    let pth = tiny_pth(dir.path());
    let w = weights::load(&pth, Some(labels())).unwrap();
    for f16 in [false, true] {
        let out = dir.path().join(format!("engine_{f16}.safetensors"));
        weights::save(&out, &w, f16).unwrap();
        let back = weights::load(&out, None).unwrap();
        assert_eq!(back.meta.labels.as_deref(), Some(&labels()[..]));
        assert_eq!(back.params.input_size, 64);
        for ((k, _, a), (_, _, b)) in back
            .params
            .to_named()
            .iter()
            .zip(w.params.to_named().iter())
        {
            // Values were f16 already, so both encodings are exact.
            assert_eq!(a, b, "{k}");
        }
    }
}

/// Writes a safetensors file of the reference layout at 64² with one tensor altered.
fn write_variant(path: &Path, alter: impl Fn(&str, &mut Vec<usize>, &mut Vec<f32>) -> bool) {
    let heads = HeadSpec {
        terrain: Some(4),
        friction: false,
    };
    let mut owned: Vec<(String, Vec<usize>, Vec<f32>)> = Vec::new();
    for (k, mut s) in expected_tensors(64, heads).unwrap() {
        let mut v = seeded_tensor(1, &k, &s);
        if alter(&k, &mut s, &mut v) {
            owned.push((k, s, v));
        }
    }
    let views: Vec<(String, Vec<usize>, &[f32])> = owned
        .iter()
        .map(|(k, s, v)| (k.clone(), s.clone(), &v[..]))
        .collect();
    let bytes = weights::safetensors::write(&views, Default::default(), false).unwrap();
    std::fs::write(path, bytes).unwrap();
}

fn load_err(path: &Path, labels: Option<Vec<String>>) -> String {
    let e = weights::load(path, labels)
        .expect_err("must be rejected")
        .to_string();
    assert!(
        e.contains(&path.display().to_string()),
        "message names the file: {e}"
    );
    e
}

#[test]
fn bad_weights_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let p = |n: &str| d.join(n);

    std::fs::write(p("empty.pth"), b"").unwrap();
    assert!(load_err(&p("empty.pth"), None).contains("empty"));

    std::fs::write(
        p("random.bin"),
        (0..4096u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    assert!(load_err(&p("random.bin"), None).contains("neither a torch.save"));

    let pth = std::fs::read(tiny_pth(d)).unwrap();
    std::fs::write(p("truncated.pth"), &pth[..pth.len() / 2]).unwrap();
    load_err(&p("truncated.pth"), None);

    write_variant(&p("good.safetensors"), |_, _, _| true);
    let good = std::fs::read(p("good.safetensors")).unwrap();
    std::fs::write(p("truncated.safetensors"), &good[..good.len() - 1000]).unwrap();
    load_err(&p("truncated.safetensors"), None);

    write_variant(&p("missing.safetensors"), |k, _, _| {
        k != "backbone.denseblock2.denselayer7.norm2.running_var"
    });
    assert!(load_err(&p("missing.safetensors"), None)
        .contains("missing tensor backbone.denseblock2.denselayer7.norm2.running_var"));

    write_variant(&p("shape.safetensors"), |k, s, v| {
        if k == "reduce1.weight" {
            s[1] = 161;
            v.resize(s.iter().product(), 0.0);
        }
        true
    });
    let e = load_err(&p("shape.safetensors"), None);
    assert!(e.contains("reduce1.weight") && e.contains("161"), "{e}");

    write_variant(&p("nan.safetensors"), |k, _, v| {
        if k == "fc2.weight" {
            v[77] = f32::NAN;
        }
        true
    });
    let e = load_err(&p("nan.safetensors"), None);
    assert!(e.contains("fc2.weight") && e.contains("non-finite"), "{e}");

    write_variant(&p("inf.safetensors"), |k, _, v| {
        if k == "backbone.norm0.running_var" {
            v[0] = f32::INFINITY;
        }
        true
    });
    assert!(load_err(&p("inf.safetensors"), None).contains("backbone.norm0.running_var"));

    // fc1 sized for the paper's 1944 inputs: no square input gives it.
    write_variant(&p("fc1944.safetensors"), |k, s, v| {
        if k == "fc1.weight" {
            s[1] = 1944;
            v.resize(1550 * 1944, 0.0);
        }
        true
    });
    let e = load_err(&p("fc1944.safetensors"), None);
    assert!(e.contains("1944") && e.contains("not a square"), "{e}");

    // Labels must match the terrain head (4 classes).
    let e = load_err(&p("good.safetensors"), Some(vec!["a".into(), "b".into()]));
    assert!(e.contains("2 labels") && e.contains("4 outputs"), "{e}");

    // A non-float tensor where a weight belongs.
    let st = SafeTensors::deserialize(&good).unwrap();
    let ints: Vec<u8> = vec![0u8; 64 * 4];
    let mut views: Vec<(String, safetensors::tensor::TensorView<'_>)> = st
        .tensors()
        .into_iter()
        .filter(|(k, _)| k != "backbone.norm0.weight")
        .collect();
    views.push((
        "backbone.norm0.weight".into(),
        safetensors::tensor::TensorView::new(safetensors::Dtype::I32, vec![64], &ints).unwrap(),
    ));
    std::fs::write(
        p("int.safetensors"),
        safetensors::serialize(views, &None).unwrap(),
    )
    .unwrap();
    let e = load_err(&p("int.safetensors"), None);
    assert!(
        e.contains("backbone.norm0.weight") && e.contains("non-float"),
        "{e}"
    );

    // Not a file at all.
    assert!(weights::load(&p("nope.pth"), None)
        .unwrap_err()
        .to_string()
        .contains("nope.pth"));
}

#[test]
fn checkpoint_labels_without_terrain_head_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("noheads.safetensors");
    write_variant(&f, |k, _, _| !k.starts_with("head_terrain"));
    let e = load_err(&f, Some(vec!["a".into()]));
    assert!(e.contains("no terrain head"), "{e}");
}
