//! The OOD score (src/ood.rs): statistics stored with the bundled weights parse; the
//! held-out classes (concrete, gravel, mulch — never trained on) score clearly higher than
//! validation rows of the training classes (AUROC pinned to python/evaluate.py's figure on
//! the subset and required above 0.7); validation rows score like training rows; a
//! synthetic pattern unlike any terrain scores above the training 99th percentile; malformed
//! statistics are errors.

use rsnet::dataset::{predict, Dataset};
use rsnet::engine::{BackendChoice, Engine};
use rsnet::ood::{auroc, OodStats};
use std::path::Path;

#[test]
fn heldout_classes_score_higher() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let ds = Dataset::open(&root.join("data/test_subset")).unwrap();
    let w = rsnet::weights::load(&root.join("weights/rsnet-default.safetensors"), None).unwrap();
    let st = OodStats::from_meta(&w.meta)
        .unwrap()
        .expect("bundled weights carry OOD statistics");
    assert_eq!(st.labels, w.meta.labels.clone().unwrap());
    let mut e = Engine::new(w, BackendChoice::Cpu).unwrap();
    let (va, ho) = (ds.indices(&["val"]), ds.indices(&["heldout"]));
    let all: Vec<usize> = va.iter().chain(&ho).copied().collect();
    let p = predict(&mut e, &ds, &all, 16, None).unwrap();
    let s: Vec<f32> = (0..all.len())
        .map(|j| st.score(p.xf_stats(j)).unwrap())
        .collect();
    let a = auroc(&s[..va.len()], &s[va.len()..]);
    let want: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("data/test_subset/evaluate.json")).unwrap(),
    )
    .unwrap();
    assert!(
        (a - want["rsnet"]["ood_auroc"].as_f64().unwrap()).abs() < 0.02,
        "AUROC {a}"
    );
    assert!(
        a > 0.7,
        "held-out classes do not score clearly higher: AUROC {a}"
    );
    let mut v: Vec<f32> = s[..va.len()].to_vec();
    v.sort_by(f32::total_cmp);
    assert!(
        (v[v.len() / 2] as f64) < st.train_p95,
        "median val score {}",
        v[v.len() / 2]
    );
    // A saturated magenta/green checkerboard is nothing the network was trained on.
    let check: Vec<u8> = (0..64 * 64)
        .flat_map(|i| {
            if ((i % 64) / 8 + (i / 64) / 8) % 2 == 0 {
                [255, 0, 255]
            } else {
                [0, 255, 0]
            }
        })
        .collect();
    let img = rsnet::preprocess::Rgb8::new(64, 64, check).unwrap();
    let out = e.run_images(&[img]).unwrap();
    let far = st.score(out.xf_stats(0)).unwrap() as f64;
    assert!(
        far > st.train_p99,
        "checkerboard scores {far}, p99 {}",
        st.train_p99
    );
    assert!(st.score(&[0.0; 10]).is_err());
    assert!(st.score(&[f32::NAN; 320]).is_err());
}

#[test]
fn malformed_statistics_are_errors() {
    assert!(OodStats::parse("{").is_err());
    let e = OodStats::parse(r#"{"k":1,"mean":[0.0]}"#)
        .unwrap_err()
        .to_string();
    assert!(e.contains("format"), "{e}");
    let e = OodStats::parse(
        r#"{"format":"xf-stats-relative-mahalanobis-v2","k":1,"mean":[0.0],"scale":[1.0],
            "components":[[0.0]],"class_means":[[0.0]],"cov_inv":[[1.0]],
            "background_mean":[0.0],"background_cov_inv":[[1.0]],"train_p95":1,"train_p99":2}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("320"), "{e}");
    assert_eq!(auroc(&[0.0, 1.0], &[2.0, 3.0]), 1.0);
    assert_eq!(auroc(&[1.0], &[1.0]), 0.5);
}
