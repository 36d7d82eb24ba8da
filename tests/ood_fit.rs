//! `OodStats::fit` (what `rsnet finetune` uses to refit the OOD statistics) against
//! `python/train.py`'s `ood_stats` on the same synthetic features (tests/data/
//! golden_ood_fit.safetensors, written by python/make_goldens.py): same k, same scores of the
//! fitting rows and of far-off probe rows, same percentiles; bad input is an error.

mod common;

use common::{golden_bytes, tensor};
use rsnet::ood::OodStats;
use safetensors::SafeTensors;

#[test]
fn fit_matches_train_py() {
    let bytes = golden_bytes("golden_ood_fit.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let meta = meta.metadata().clone().unwrap();
    let m = |k: &str| meta[k].parse::<f64>().unwrap();
    let classes: Vec<usize> = tensor(&st, "classes").iter().map(|&c| c as usize).collect();
    let labels: Vec<String> = (0..m("classes") as usize)
        .map(|i| format!("c{i}"))
        .collect();
    let fit = tensor(&st, "features_fit");
    let s = OodStats::fit(&fit, &classes, labels, m("var_kept")).unwrap();
    assert_eq!(s.k as f64, m("k"));
    for (what, feats, want) in [
        ("fit", &fit, tensor(&st, "scores_fit")),
        (
            "probe",
            &tensor(&st, "features_probe"),
            tensor(&st, "scores_probe"),
        ),
    ] {
        let scale = want.iter().fold(1.0f32, |a, v| a.max(v.abs()));
        for (i, (f, w)) in feats.chunks_exact(320).zip(&want).enumerate() {
            let g = s.score(f).unwrap();
            assert!((g - w).abs() <= 1e-3 * scale, "{what} row {i}: {g} vs {w}");
        }
    }
    assert!((s.train_p95 - m("train_p95")).abs() < 1e-3 * m("train_p95").abs());
    assert!((s.train_p99 - m("train_p99")).abs() < 1e-3 * m("train_p99").abs());
    // the stored JSON form round-trips through the reader the engine uses
    let back = OodStats::parse(&serde_json::to_string(&s).unwrap()).unwrap();
    assert_eq!(
        back.score(&fit[..320]).unwrap(),
        s.score(&fit[..320]).unwrap()
    );
}

#[test]
fn bad_input_is_an_error() {
    let f = vec![1.0f32; 3 * 320];
    let l = |n: usize| (0..n).map(|i| format!("c{i}")).collect::<Vec<_>>();
    let e = OodStats::fit(&f, &[0, 0, 0], l(2), 0.9)
        .unwrap_err()
        .to_string();
    assert!(e.contains("\"c1\" has no rows"), "{e}");
    assert!(OodStats::fit(&f, &[0, 0, 5], l(2), 0.9).is_err());
    assert!(OodStats::fit(&f[..10], &[0], l(1), 0.9).is_err());
    let mut nan = f.clone();
    nan[7] = f32::NAN;
    assert!(OodStats::fit(&nan, &[0, 0, 0], l(1), 0.9).is_err());
}
