//! `rsnet eval` on the committed test subset reproduces `python/evaluate.py`'s figures for
//! the bundled weights (data/test_subset/evaluate.json), and bad datasets are clear errors.

use rsnet::dataset::Dataset;
use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn eval_matches_evaluate_py_on_the_subset() {
    let out = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .current_dir(root())
        .args([
            "eval",
            "data/test_subset",
            "--backend",
            "cpu",
            "--json",
            "--out",
        ])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8(o.stdout).unwrap();
    let got: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let want: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("data/test_subset/evaluate.json")).unwrap(),
    )
    .unwrap();
    let (g, w) = (&got["rsnet"], &want["rsnet"]);
    assert_eq!(g["trained"], true, "the bundled default must be trained");
    // f32 is the reference: nothing to compare it with.
    assert_eq!(g["precision"], "f32");
    assert!(g.get("vs_f32").is_none());
    for key in ["mse_mean", "mse_std", "friction_mae", "heldout_mse_mean"] {
        let (a, b) = (g[key].as_f64().unwrap(), w[key].as_f64().unwrap());
        assert!(
            (a - b).abs() < 1e-4,
            "{key}: rsnet eval {a} vs evaluate.py {b}"
        );
    }
    assert!((g["ood_auroc"].as_f64().unwrap() - w["ood_auroc"].as_f64().unwrap()).abs() < 0.02);
    assert_eq!(g["confusion"], w["confusion"]);
    assert_eq!(g["n"], 48);
    // the curves' quality, the same definitions as evaluate.py
    for key in ["roughness_mean", "target_roughness_mean"] {
        let (a, b) = (g[key].as_f64().unwrap(), w[key].as_f64().unwrap());
        assert!(
            (a - b).abs() < 1e-3 * b,
            "{key}: rsnet eval {a} vs evaluate.py {b}"
        );
    }
    assert_eq!(g["dead_bands"], w["dead_bands"]);
    assert!(out.path().join("confusion.png").is_file());
    // The spectra are meaningful: far below the error of predicting zeros (≈ mean R² ≈ 0.1).
    assert!(g["mse_mean"].as_f64().unwrap() < 0.03);
}

/// `rsnet eval --rescale F` takes the same crops as python/train.py's `rescale_crop` (the
/// scale augmentation): its figures on the subset match `evaluate.py --rescale F`'s.
#[test]
fn rescaled_eval_matches_evaluate_py() {
    for f in ["0.5", "2"] {
        let out = tempfile::tempdir().unwrap();
        let o = Command::new(env!("CARGO_BIN_EXE_rsnet"))
            .current_dir(root())
            .args([
                "eval",
                "data/test_subset",
                "--backend",
                "cpu",
                "--json",
                "--rescale",
                f,
            ])
            .arg("--out")
            .arg(out.path())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let stdout = String::from_utf8(o.stdout).unwrap();
        let got: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
        let want: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(
                root().join(format!("data/test_subset/evaluate_rescale_{f}.json")),
            )
            .unwrap(),
        )
        .unwrap();
        let (g, w) = (&got["rsnet"], &want["rsnet"]);
        assert_eq!(g["rescale"].as_f64(), w["rescale"].as_f64(), "{f}");
        for key in ["mse_mean", "friction_mae"] {
            let (a, b) = (g[key].as_f64().unwrap(), w[key].as_f64().unwrap());
            assert!(
                (a - b).abs() < 1e-4,
                "--rescale {f} {key}: rsnet eval {a} vs evaluate.py {b}"
            );
        }
        assert_eq!(g["confusion"], w["confusion"], "--rescale {f}");
    }
    for bad in ["0", "-1", "nan", "100"] {
        let o = Command::new(env!("CARGO_BIN_EXE_rsnet"))
            .current_dir(root())
            .args(["eval", "data/test_subset", "--backend", "cpu"])
            .arg(format!("--rescale={bad}"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("--rescale") && !err.contains("panicked"),
            "{bad}: {err}"
        );
    }
}

#[test]
fn missing_index_and_wrong_spectrum_size_are_errors() {
    let d = tempfile::tempdir().unwrap();
    let e = Dataset::open(d.path()).unwrap_err().to_string();
    assert!(e.contains("no index.csv"), "{e}");
    std::fs::write(
        d.path().join("index.csv"),
        "file,class,split,mu\na.png,grass,val,0.5\n",
    )
    .unwrap();
    std::fs::write(d.path().join("spectra.f32"), vec![0u8; 1549 * 4]).unwrap();
    let e = Dataset::open(d.path()).unwrap_err().to_string();
    assert!(
        e.contains("spectra.f32 has 6196 bytes") && e.contains("1550"),
        "{e}"
    );
    std::fs::write(d.path().join("index.csv"), "file,klass\na.png,grass\n").unwrap();
    let e = Dataset::open(d.path()).unwrap_err().to_string();
    assert!(e.contains("lacks file, class or split"), "{e}");
}

#[test]
fn unknown_class_in_scored_split_is_an_error() {
    let d = tempfile::tempdir().unwrap();
    let img = root().join("data/test_subset/img");
    let first = std::fs::read_dir(&img)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    std::fs::write(
        d.path().join("index.csv"),
        format!(
            "file,class,split,mu\n\"{}\",lava,val,0.5\n",
            first.display()
        ),
    )
    .unwrap();
    std::fs::write(d.path().join("spectra.f32"), vec![0u8; 1550 * 4]).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .current_dir(root())
        .args(["eval", "--backend", "cpu"])
        .arg(d.path())
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("class \"lava\"") && !err.contains("panicked"),
        "{err}"
    );
}
