//! Hostile numeric arguments and datasets: hyper-parameters that are NaN or out of range,
//! batch sizes whose products size allocations, and a dataset whose spectra file claims
//! gigabytes. Each is refused with exit 1 (or 2 for what the argument parser refuses) and a
//! message giving the limit, within a bound on peak memory, before any expensive work.

#[path = "hostile_support/mod.rs"]
mod support;

use rsnet::finetune::{FinetuneConfig, Targets};
use std::path::Path;
use support::*;

fn finetune(data: &Path, out: &Path, extra: &[&str]) -> Outcome {
    let mut args: Vec<std::ffi::OsString> = vec![
        "finetune".into(),
        "--data".into(),
        data.into(),
        "--task".into(),
        "friction".into(),
        "-o".into(),
        out.into(),
        "--backend".into(),
        "cpu".into(),
    ];
    args.extend(extra.iter().map(|a| a.into()));
    run_capped(&args, AS_LIMIT, 60)
}

#[test]
fn finetune_hyper_parameters_are_checked_before_any_work() {
    let d = tempfile::tempdir().unwrap();
    // The dataset does not exist: validation must answer first.
    let data = d.path().join("no-dataset");
    let out = d.path().join("out.safetensors");
    for (flag, value, needle) in [
        (
            "--lr",
            "NaN",
            "learning rate must be finite, > 0 and <= 1 (got NaN)",
        ),
        ("--lr", "inf", "learning rate must be finite"),
        ("--lr=-0.1", "", "learning rate must be finite"),
        ("--lr", "1e9", "<= 1 (got 1000000000)"),
        ("--epochs", "0", "epochs must be in 1..=100000 (got 0)"),
        ("--epochs", "100000000", "epochs must be in 1..=100000"),
        ("--batch", "0", "batch must be in 1..=4096 (got 0)"),
        ("--batch", "100000000", "batch must be in 1..=4096"),
        ("--patience", "0", "patience must be at least 1"),
        (
            "--val-frac",
            "NaN",
            "validation fraction must be finite, > 0 and < 1",
        ),
        ("--val-frac", "1.5", "validation fraction"),
    ] {
        let args: Vec<&str> = [flag, value]
            .into_iter()
            .filter(|a| !a.is_empty())
            .collect();
        let o = finetune(&data, &out, &args);
        o.refused(&[needle]);
        assert!(!out.exists());
    }
}

#[test]
fn training_that_diverges_is_an_error_not_garbage_weights() {
    // Targets that make the loss overflow (the library is given them directly; datasets
    // refuse non-finite mu): no head comes back.
    let n = 8;
    let bands = rsnet::model::config::BANDS;
    let x = vec![0.1f32; n * bands];
    let y = Targets::Values(
        (0..n)
            .map(|i| if i == 3 { f32::INFINITY } else { 0.5 })
            .collect(),
    );
    let cfg = FinetuneConfig {
        epochs: 5,
        lr: 1.0,
        ..Default::default()
    };
    let e = match rsnet::finetune::train_head(&x, &y, &x, &y, &cfg, |_, _, _| {}) {
        Ok((_, report)) => panic!("diverged training returned a head: {report:?}"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("fine-tuning diverged"), "{e}");
    // NaN learning rate through the library: the same check as the CLI.
    let cfg = FinetuneConfig {
        lr: f32::NAN,
        ..Default::default()
    };
    let y = Targets::Values(vec![0.5; n]);
    let e = rsnet::finetune::train_head(&x, &y, &x, &y, &cfg, |_, _, _| {})
        .expect_err("NaN lr is refused")
        .to_string();
    assert!(e.contains("learning rate must be finite"), "{e}");
}

#[test]
fn a_dataset_claiming_gigabytes_is_refused_before_reading() {
    let d = tempfile::tempdir().unwrap();
    let ds = d.path().join("ds");
    std::fs::create_dir(&ds).unwrap();
    std::fs::copy(data("preprocess_small_src.png"), ds.join("a.png")).unwrap();
    std::fs::write(
        ds.join("index.csv"),
        "file,class,split,mu\na.png,grass,train,0.5\n",
    )
    .unwrap();
    // A sparse 64 GiB spectra.f32 (no disk used).
    let f = std::fs::File::create(ds.join("spectra.f32")).unwrap();
    f.set_len(64 << 30).unwrap();
    drop(f);
    let out = d.path().join("o.safetensors");
    finetune(&ds, &out, &[]).refused(&["dataset spectra", "64.0 GiB, over the limit of 8.0 GiB"]);
    // Within the limit but not the size the rows need: refused from the size alone.
    let f = std::fs::File::create(ds.join("spectra.f32")).unwrap();
    f.set_len(4 << 30).unwrap();
    drop(f);
    finetune(&ds, &out, &[])
        .refused(&["spectra.f32 has 4294967296 bytes; 1 rows × 1550 bands × 4 bytes = 6200"]);
    // A missing image is found before the spectra are read.
    std::fs::File::create(ds.join("spectra.f32"))
        .unwrap()
        .set_len(6200)
        .unwrap();
    std::fs::write(
        ds.join("index.csv"),
        "file,class,split,mu\nmissing.png,grass,train,0.5\n",
    )
    .unwrap();
    finetune(&ds, &out, &[]).refused(&["row 2: image", "missing.png", "is not a file"]);
    // A non-finite friction coefficient.
    std::fs::write(
        ds.join("index.csv"),
        "file,class,split,mu\na.png,grass,train,inf\n",
    )
    .unwrap();
    finetune(&ds, &out, &[]).refused(&["row 2: mu inf is not a finite number >= 0"]);
    // A forged value is quoted in messages.
    std::fs::write(
        ds.join("index.csv"),
        "file,class,split,mu\na.png,grass,train,\"0.5\x1b[2J\"\n",
    )
    .unwrap();
    let e = finetune(&ds, &out, &[])
        .refused(&["mu \"0.5\\u{1b}[2J\" is not a number"])
        .to_string();
    assert!(!e.contains('\x1b'), "{e}");
}

#[test]
fn batch_sizes_are_bounded_alone_and_with_the_input_size() {
    // Alone: the argument parser's range (usage error, exit 2).
    let img = data("preprocess_small_src.png");
    let o = run_capped(
        &[
            "infer".as_ref(),
            "--backend".as_ref(),
            "cpu".as_ref(),
            "--batch".as_ref(),
            "100000".as_ref(),
            img.as_os_str(),
        ],
        AS_LIMIT,
        60,
    );
    assert_eq!(o.code, Some(2), "{}", o.stderr);
    assert!(o.stderr.contains("1..=4096"), "{}", o.stderr);
    // With the input size: the library refuses batch × 3 × s² beyond its limit, with the
    // largest batch that fits.
    let e = rsnet::preprocess::check_batch(4096, 1024)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("over the limit of 134217728 input values") && e.contains("at most 42"),
        "{e}"
    );
    assert!(rsnet::preprocess::check_batch(16, 224).is_ok());
    assert!(rsnet::preprocess::check_batch(0, 64).is_err());
    assert!(rsnet::preprocess::check_batch(usize::MAX, 64).is_err());
}
