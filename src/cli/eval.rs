//! `rsnet eval`: the paper's RS-Net figures over a dataset directory (`index.csv` +
//! `spectra.f32`, see `data/README.md`), computed by [`crate::eval::evaluate`]: spectral MSE
//! mean ± std, roughness and dead bands of the predicted curves, terrain confusion matrix and
//! per-class accuracy, friction MAE, and, when the weights carry OOD statistics and the
//! dataset has held-out rows, the OOD score's AUROC — optionally on patches seen at another
//! scale (`--rescale`). The same figures as `python/evaluate.py`.

use super::common::EngineArgs;
use crate::dataset::{check_scale, Dataset};
use crate::error::{Error, Result};
use crate::eval::{evaluate, EvalOptions};
use serde_json::json;
use std::path::{Path, PathBuf};

/// Arguments of `rsnet eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset directory (index.csv + spectra.f32 + images).
    #[arg(value_name = "DATASET_DIR")]
    data: PathBuf,
    #[command(flatten)]
    engine: EngineArgs,
    /// Split(s) scored, comma-separated.
    #[arg(long, default_value = "val", value_delimiter = ',')]
    split: Vec<String>,
    /// Patches per batch.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=4096))]
    batch: u32,
    /// Score every patch seen at this magnification: 2 = the centred half of the patch
    /// (closer), 0.5 = the patch mirror-extended to twice its side (farther); then resized to
    /// the network input like any patch.
    #[arg(long, default_value_t = 1.0, value_name = "F")]
    rescale: f32,
    /// Directory for confusion.png (created).
    #[arg(
        short,
        long = "output",
        visible_alias = "out",
        value_name = "DIR",
        default_value = "out/eval-rs"
    )]
    out: PathBuf,
    /// Print the figures as one JSON line (last line of stdout) instead of tables.
    #[arg(long)]
    json: bool,
}

/// Runs `rsnet eval`.
pub fn run(a: Args) -> Result<()> {
    check_scale(a.rescale).map_err(|e| Error::Input(format!("--rescale: {e}")))?;
    let ds = Dataset::open(&a.data)?;
    let weights = a.engine.weights.load()?;
    let mut engine = a.engine.open_weights(weights)?;
    let opts = EvalOptions {
        splits: a.split.clone(),
        batch: a.batch as usize,
        rescale: a.rescale,
    };
    // scored rows, then the held-out rows among the rest (what evaluate runs)
    let n = (0..ds.len())
        .filter(|&i| {
            let sp = ds.samples[i].split.as_str();
            sp == "heldout" || a.split.iter().any(|s| s == sp)
        })
        .count();
    let bar = super::common::progress_bar(n as u64, "eval", "patches");
    let rep = evaluate(&mut engine, &ds, &opts, Some(&|k| bar.inc(k as u64)));
    bar.finish_and_clear();
    let rep = rep?;
    let split = a.split.join(",");
    let mut r = serde_json::to_value(&rep).expect("report serialises");
    r["backend"] = json!(engine.backend().name());
    r["trained"] = json!(engine.weights().meta.trained);
    let scale_note = if a.rescale == 1.0 {
        String::new()
    } else {
        format!(", patches rescaled {}×", a.rescale)
    };
    let mut text = vec![format!(
        "spectral MSE ({split} split, {} patches{scale_note}): {:.5} ± {:.5}",
        rep.n, rep.mse_mean, rep.mse_std
    )];
    text.push(format!(
        "roughness mean |s[b+1] − s[b]|: {:.3e} (targets {:.3e}, {:.1}×); bands 0 for every patch: {}",
        rep.roughness_mean,
        rep.target_roughness_mean,
        rep.roughness_mean / rep.target_roughness_mean.max(f64::MIN_POSITIVE),
        rep.dead_bands.len()
    ));
    if let Some(t) = &rep.terrain {
        let l = &t.labels;
        text.push("terrain (rows true, columns predicted):".into());
        let w = l.iter().map(|x| x.len()).max().unwrap_or(8).max(8);
        text.push(format!(
            "  {:w$} {}   accuracy",
            "",
            l.iter().map(|x| format!(" {x:>w$}")).collect::<String>()
        ));
        for (c, row) in t.confusion.iter().enumerate() {
            text.push(format!(
                "  {:w$} {}   {}",
                l[c],
                row.iter().map(|v| format!(" {v:>w$}")).collect::<String>(),
                match t.per_class_accuracy[&l[c]] {
                    Some(acc) => format!("{acc:.3}"),
                    None => "-".into(),
                }
            ));
        }
        text.push(format!("  overall accuracy {:.3}", t.accuracy));
        std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
        let png = a.out.join("confusion.png");
        confusion_png(
            &png,
            &t.confusion,
            l,
            &format!("RS-Net terrain, {split} split{scale_note}"),
        )?;
        r["confusion_png"] = json!(png.display().to_string());
    }
    if let Some(e) = rep.friction_mae {
        text.push(format!("friction MAE: {e:.4}"));
    }
    if let Some(e) = rep.friction_mae_heldout {
        text.push(format!("friction MAE (held-out classes): {e:.4}"));
    }
    if let Some(hm) = rep.heldout_mse_mean {
        text.push(format!("held-out classes spectral MSE: {hm:.5}"));
    }
    if let Some(au) = rep.ood_auroc {
        text.push(format!("OOD score AUROC ({split} vs held-out): {au:.3}"));
    }
    if let Some(v) = &rep.vs_f32 {
        let labels = match v.label_agreement {
            Some(f) => format!(
                "terrain class equal to f32's on {:.1} % of them, ",
                100.0 * f
            ),
            None => String::new(),
        };
        text.push(format!(
            "{} against the f32 CPU path ({} patches): {labels}spectrum within {:.2e} × max|f32|",
            rep.precision, v.n, v.spectrum_max_err_rel
        ));
    }
    if a.json {
        println!("{}", json!({ "rsnet": r }));
    } else {
        for l in text {
            println!("{l}");
        }
    }
    Ok(())
}

/// A confusion-matrix heat map (row-normalised colour, counts written in each cell), with
/// the overall accuracy under the title and each true class's accuracy beside its row.
pub fn confusion_png(path: &Path, cm: &[Vec<usize>], labels: &[String], title: &str) -> Result<()> {
    use plotters::prelude::*;
    crate::plot::ensure_fonts();
    let k = cm.len();
    let cell = 70u32;
    let (left, top, acc_w) = (110u32, 84u32, 110u32);
    let (w, h) = (left + cell * k as u32 + acc_w, top + cell * k as u32 + 80);
    let total: usize = cm.iter().flatten().sum();
    let right: usize = (0..k).map(|i| cm[i].get(i).copied().unwrap_or(0)).sum();
    let overall = match crate::eval::accuracy(cm) {
        Some(a) => format!("accuracy {a:.3} ({right} of {total} patches on the diagonal)"),
        None => "accuracy: no patches".to_string(),
    };
    let per_class = crate::eval::per_class_accuracy(cm);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let e = |m: String| Error::Other(format!("plot {}: {m}", path.display()));
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let font = ("sans-serif", 15).into_font();
        root.draw(&Text::new(
            title.to_string(),
            (10, 15),
            ("sans-serif", 18).into_font(),
        ))
        .map_err(|x| e(x.to_string()))?;
        root.draw(&Text::new(
            overall,
            (10, 40),
            ("sans-serif", 16).into_font(),
        ))
        .map_err(|x| e(x.to_string()))?;
        root.draw(&Text::new(
            "class accuracy",
            ((left + cell * k as u32 + 6) as i32, (top - 20) as i32),
            ("sans-serif", 13).into_font(),
        ))
        .map_err(|x| e(x.to_string()))?;
        for (i, row) in cm.iter().enumerate() {
            let acc = per_class[i].map_or("n/a".to_string(), |a| format!("{a:.2}"));
            root.draw(&Text::new(
                acc,
                (
                    (left + cell * k as u32 + 20) as i32,
                    (top + cell * i as u32 + cell / 2 - 8) as i32,
                ),
                font.clone(),
            ))
            .map_err(|x| e(x.to_string()))?;
            let n = row.iter().sum::<usize>().max(1) as f64;
            for (j, &v) in row.iter().enumerate() {
                let f = v as f64 / n;
                let c = RGBColor(
                    (255.0 - 200.0 * f) as u8,
                    (255.0 - 150.0 * f) as u8,
                    (255.0 - 60.0 * f) as u8,
                );
                let (x0, y0) = (
                    (left + cell * j as u32) as i32,
                    (top + cell * i as u32) as i32,
                );
                root.draw(&Rectangle::new(
                    [(x0, y0), (x0 + cell as i32, y0 + cell as i32)],
                    c.filled(),
                ))
                .map_err(|x| e(x.to_string()))?;
                root.draw(&Rectangle::new(
                    [(x0, y0), (x0 + cell as i32, y0 + cell as i32)],
                    BLACK.mix(0.3),
                ))
                .map_err(|x| e(x.to_string()))?;
                let col = if f > 0.6 { WHITE } else { BLACK };
                root.draw(&Text::new(
                    v.to_string(),
                    (x0 + cell as i32 / 2 - 8, y0 + cell as i32 / 2 - 8),
                    font.clone().color(&col),
                ))
                .map_err(|x| e(x.to_string()))?;
            }
            root.draw(&Text::new(
                labels[i].clone(),
                (8, (top + cell * i as u32 + cell / 2 - 8) as i32),
                font.clone(),
            ))
            .map_err(|x| e(x.to_string()))?;
        }
        for (j, l) in labels.iter().enumerate() {
            root.draw(&Text::new(
                l.clone(),
                (
                    (left + cell * j as u32 + 4) as i32,
                    (top + cell * k as u32 + 8) as i32,
                ),
                font.clone(),
            ))
            .map_err(|x| e(x.to_string()))?;
        }
        root.draw(&Text::new(
            "predicted →  (rows: true class)".to_string(),
            (left as i32, (top + cell * k as u32 + 40) as i32),
            font.clone(),
        ))
        .map_err(|x| e(x.to_string()))?;
        root.present().map_err(|x| e(x.to_string()))?;
    }
    crate::io::write_atomic(path, &crate::plot::png_bytes(w, h, &buf)?)
}
