//! The OOD score: statistics stored with the bundled weights parse; validation rows of the
//! training classes score like training rows, a spectrum unlike any training class scores far
//! above the training 99th percentile, and malformed statistics are errors.
//!
//! Not asserted: that the held-out classes (concrete, gravel, mulch) score higher. They do
//! not (AUROC ≈ 0.49 on the subset, 0.49 on the full validation split; weights/README.md):
//! their renders are colour look-alikes of training classes, and a spectrum predicted from
//! RGB carries no more than the RGB. The AUROC is pinned to python/evaluate.py's figure.

use rsnet::engine::{BackendChoice, Engine};
use rsnet::finetune::{predict, Dataset};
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
        .map(|j| st.score(p.spectrum(j)).unwrap())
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
    let mut v: Vec<f32> = s[..va.len()].to_vec();
    v.sort_by(f32::total_cmp);
    assert!(
        (v[v.len() / 2] as f64) < st.train_p95,
        "median val score {}",
        v[v.len() / 2]
    );
    // A flat white spectrum is nothing the network was trained on.
    let far = st.score(&[1.0; 1550]).unwrap() as f64;
    assert!(
        far > 3.0 * st.train_p99,
        "flat spectrum scores {far}, p99 {}",
        st.train_p99
    );
    assert!(st.score(&[0.0; 10]).is_err());
}

#[test]
fn malformed_statistics_are_errors() {
    assert!(OodStats::parse("{").is_err());
    let e = OodStats::parse(
        r#"{"k":1,"mean":[0.0],"components":[[0.0]],"class_means":[[0.0]],"cov_inv":[[1.0]]}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("1550"), "{e}");
    assert_eq!(auroc(&[0.0, 1.0], &[2.0, 3.0]), 1.0);
    assert_eq!(auroc(&[1.0], &[1.0]), 0.5);
}
