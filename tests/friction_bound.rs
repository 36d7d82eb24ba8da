//! The conservative friction bound μ_lo (src/friction_bound.rs) of the bundled default: the
//! weights carry it, the engine reports it beside μ̂ (never above it, never below 0), it
//! covers the true μ on the committed test subset's validation rows about as often as the
//! model card says it does on the whole validation split, and `rsnet infer` and `rsnet map`
//! put it in their outputs.

use rsnet::dataset::Dataset;
use rsnet::engine::{BackendChoice, Engine};
use rsnet::friction_bound::FrictionBound;
use rsnet::preprocess::load_image;
use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn bundled_bound_covers_the_true_mu_on_the_subset() {
    let ds = Dataset::open(&root().join("data/test_subset")).unwrap();
    let w = rsnet::weights::load_default().unwrap();
    let bound = FrictionBound::from_meta(&w.meta)
        .unwrap()
        .expect("the bundled default carries a friction bound");
    assert_eq!(
        bound.class_margins.len(),
        w.meta.labels.as_ref().unwrap().len()
    );
    let mut e = Engine::new(w, BackendChoice::Cpu).unwrap();
    assert_eq!(e.friction_bound(), Some(&bound));
    let rows = ds.indices(&["val"]);
    let imgs: Vec<_> = rows
        .iter()
        .map(|&i| load_image(&ds.samples[i].file).unwrap())
        .collect();
    let out = e.run_images(&imgs).unwrap();
    let mut covered = 0;
    for (j, &i) in rows.iter().enumerate() {
        let (mu, lo) = (out.friction(j).unwrap(), out.friction_lo(j).unwrap());
        assert!(
            (0.0..=mu.max(0.0)).contains(&lo),
            "row {i}: μ_lo {lo} vs μ̂ {mu}"
        );
        let want = bound.lower(mu, out.terrain_class(j));
        assert_eq!(lo, want);
        if ds.samples[i].mu.unwrap() >= lo - 1e-6 {
            covered += 1;
        }
    }
    let coverage = covered as f64 / rows.len() as f64;
    // 48 rows: the 0.9 of the card less two standard errors (≈ 0.087) still fails a bound
    // that covers nothing in particular (μ_lo = μ̂ covers about half)
    assert!(
        coverage >= 0.8,
        "μ_lo covers μ on {covered} of {} validation rows",
        rows.len()
    );
}

#[test]
fn infer_and_map_report_mu_lo() {
    let dir = tempfile::tempdir().unwrap();
    let img = root().join("data/test_subset/img/asphalt_0014.png");
    let o = Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .args(["infer", "--backend", "cpu", "--json"])
        .arg(&img)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = String::from_utf8(o.stdout).unwrap();
    let v: serde_json::Value = serde_json::from_str(line.lines().next().unwrap()).unwrap();
    let (mu, lo) = (
        v["friction"].as_f64().unwrap(),
        v["friction_lo"].as_f64().unwrap(),
    );
    assert!(lo <= mu && lo >= 0.0, "{v}");

    // a frame for `map`: the patch tiled 4 × 4 (a 64-px patch holds no square for a crop)
    let p = load_image(&img).unwrap();
    let frame = image::RgbImage::from_fn(256, 256, |x, y| {
        let i = (((y % 64) * 64 + x % 64) * 3) as usize;
        image::Rgb([p.data[i], p.data[i + 1], p.data[i + 2]])
    });
    let frame_path = dir.path().join("frame.png");
    frame.save(&frame_path).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .args(["map", "--backend", "cpu"])
        .arg(&frame_path)
        .arg("-o")
        .arg(dir.path().join("map"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let seg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("map/segments.json")).unwrap())
            .unwrap();
    let s = seg["segment_results"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["friction"].is_number())
        .expect("a classified segment");
    assert!(s["friction_lo"].as_f64().unwrap() <= s["friction"].as_f64().unwrap());
    // and the layer file beside the others
    assert!(dir.path().join("map/layer_friction_lo.npy").is_file());
}
