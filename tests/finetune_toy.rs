//! Head fine-tuning in Rust: on a relabelled toy task (the test subset's classes regrouped
//! into "green" = grass, mulch vs "mineral" = the rest) the trained head beats the untrained
//! one on a held-back validation split; the CLI writes weights that load and carry the labels.

use rsnet::dataset::{predict, Dataset};
use rsnet::engine::{BackendChoice, Engine};
use rsnet::finetune::{random_split, train_head, FinetuneConfig, Targets};
use rsnet::model::config::BANDS;
use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn toy(class: &str) -> usize {
    usize::from(matches!(class, "grass" | "mulch"))
}

#[test]
fn finetuned_head_beats_untrained_head_on_relabelled_task() {
    let ds = Dataset::open(&root().join("data/test_subset")).unwrap();
    let w = rsnet::weights::load(&root().join("weights/rsnet-default.safetensors"), None).unwrap();
    let mut e = Engine::new(w, BackendChoice::Cpu).unwrap();
    let all: Vec<usize> = (0..ds.len()).collect();
    let p = predict(&mut e, &ds, &all, 16, None).unwrap();
    let (tr, va) = random_split(ds.len(), 0.3, 1);
    let pick = |idx: &[usize]| -> (Vec<f32>, Targets) {
        let mut x = Vec::new();
        for &i in idx {
            x.extend_from_slice(&p.spectra[i * BANDS..(i + 1) * BANDS]);
        }
        let y = idx.iter().map(|&i| toy(&ds.samples[i].class)).collect();
        (x, Targets::Classes { y, k: 2 })
    };
    let ((xt, yt), (xv, yv)) = (pick(&tr), pick(&va));
    let cfg = FinetuneConfig {
        epochs: 150,
        patience: 30,
        ..Default::default()
    };
    let mut epochs = 0;
    let (_, r) = train_head(&xt, &yt, &xv, &yv, &cfg, |_, _, _| epochs += 1).unwrap();
    assert_eq!((r.train_n, r.val_n), (50, 22));
    assert!(epochs >= 1 && r.best_epoch >= 1);
    assert!(r.val_loss_after < r.val_loss_before, "{r:?}");
    // 16 of 22 (0.727) with the bundled 64² weights (mulch, a held-out class, comes out with
    // a trained class's spectrum, which caps this toy task); the untrained head gets 0.23
    assert!(r.val_metric_after >= 0.7, "{r:?}");
    assert!(r.val_metric_after > r.val_metric_before + 0.1, "{r:?}");
}

#[test]
fn cli_finetune_writes_loadable_weights_with_new_labels() {
    let d = tempfile::tempdir().unwrap();
    let sub = root().join("data/test_subset");
    // relabelled copy of the subset: absolute image paths, classes regrouped, no train split
    let text = std::fs::read_to_string(sub.join("index.csv")).unwrap();
    let mut out = String::from("file,class,split,mu\n");
    for l in text.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let class = if toy(f[1]) == 1 { "green" } else { "mineral" };
        out += &format!("{},{class},any,{}\n", sub.join(f[0]).display(), f[3]);
    }
    std::fs::write(d.path().join("index.csv"), out).unwrap();
    std::fs::copy(sub.join("spectra.f32"), d.path().join("spectra.f32")).unwrap();
    let w_out = d.path().join("ft.safetensors");
    let o = Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .args([
            "finetune",
            "--backend",
            "cpu",
            "--task",
            "terrain",
            "--labels",
            "green,mineral",
            "--epochs",
            "60",
            "--data",
        ])
        .arg(d.path())
        .arg("-o")
        .arg(&w_out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).lines().last().unwrap()).unwrap();
    let r = &rep["report"];
    // the loss must fall; on this seeded 50/22 split the untrained head already scores the
    // majority class (15/22) and the trained one ties it, so accuracy must only not drop
    assert!(r["val_loss_after"].as_f64().unwrap() < r["val_loss_before"].as_f64().unwrap() - 0.1);
    assert!(r["val_metric_after"].as_f64().unwrap() >= r["val_metric_before"].as_f64().unwrap());
    let w = rsnet::weights::load(&w_out, None).unwrap();
    assert_eq!(
        w.meta.labels,
        Some(vec!["green".to_string(), "mineral".to_string()])
    );
    assert!(w.meta.trained && w.params.friction.is_some());
    assert!(w.meta.extra.contains_key("finetune_terrain"));
    // OOD statistics refitted for the new classes
    let st = rsnet::ood::OodStats::from_meta(&w.meta).unwrap().unwrap();
    assert_eq!(st.labels, ["green", "mineral"]);
    assert_eq!(st.class_means.len(), 2);
    assert!(String::from_utf8_lossy(&o.stderr).contains("OOD statistics refitted"));
}
