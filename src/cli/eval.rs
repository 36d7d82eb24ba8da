//! `rsnet eval`: the paper's RS-Net figures over a dataset directory (`index.csv` +
//! `spectra.f32`, see `data/README.md`): spectral MSE mean ± std, terrain confusion matrix
//! and per-class accuracy, friction MAE, and, when the weights carry OOD statistics and the
//! dataset has held-out rows, the OOD score's AUROC. The same figures as `python/evaluate.py`.

use super::common::{open_engine_with, EngineArgs};
use crate::error::{Error, Result};
use crate::finetune::{predict, Dataset};
use crate::model::config::BANDS;
use crate::ood::{auroc, OodStats};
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
    /// Directory for confusion.png (created).
    #[arg(long, value_name = "DIR", default_value = "out/eval-rs")]
    out: PathBuf,
    /// Print the figures as one JSON line (last line of stdout) instead of tables.
    #[arg(long)]
    json: bool,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

/// Runs `rsnet eval`.
pub fn run(a: Args) -> Result<()> {
    let ds = Dataset::open(&a.data)?;
    let splits: Vec<&str> = a.split.iter().map(String::as_str).collect();
    let va = ds.indices(&splits);
    if va.is_empty() {
        return Err(Error::Other(format!(
            "dataset {}: no rows in split {}",
            a.data.display(),
            a.split.join(",")
        )));
    }
    let ho: Vec<usize> = ds
        .indices(&["heldout"])
        .into_iter()
        .filter(|i| !va.contains(i))
        .collect();
    let weights = a.engine.weights.load()?;
    let labels = weights.meta.labels.clone();
    let ood = OodStats::from_meta(&weights.meta)?;
    // Every scored row's class must be a class of the terrain head.
    let truth: Option<Vec<usize>> = match &labels {
        Some(l) => Some(
            va.iter()
                .map(|&i| {
                    let c = &ds.samples[i].class;
                    l.iter().position(|x| x == c).ok_or_else(|| {
                        Error::Other(format!(
                            "dataset {}: row {} has class {}, which is not one of the weights' classes ({}); mark it split heldout or pass --labels",
                            a.data.display(),
                            i + 2,
                            crate::error::quote(c),
                            crate::error::quote_list(l)
                        ))
                    })
                })
                .collect::<Result<Vec<_>>>()?,
        ),
        None => None,
    };
    let mut engine = open_engine_with(weights, a.engine.backend, a.engine.precision.into())?;
    let all: Vec<usize> = va.iter().chain(&ho).copied().collect();
    let bar = super::common::progress_bar(all.len() as u64, "eval", "patches");
    let p = predict(
        &mut engine,
        &ds,
        &all,
        a.batch as usize,
        Some(&|n| bar.inc(n as u64)),
    )?;
    bar.finish_and_clear();
    let nv = va.len();
    let mse: Vec<f64> = (0..all.len())
        .map(|j| {
            let t = ds.spectrum(all[j]);
            p.spectrum(j)
                .iter()
                .zip(t)
                .map(|(a, b)| ((a - b) as f64).powi(2))
                .sum::<f64>()
                / BANDS as f64
        })
        .collect();
    let (m, s) = mean_std(&mse[..nv]);
    let mut r = json!({"mse_mean": m, "mse_std": s, "n": nv, "backend": engine.backend().name(),
                       "trained": engine.weights().meta.trained});
    let mut text = vec![format!(
        "spectral MSE ({} split, {nv} patches): {m:.5} ± {s:.5}",
        a.split.join(",")
    )];
    if let (Some(probs), Some(t), Some(l)) = (&p.probs, &truth, &labels) {
        let k = p.k;
        let mut cm = vec![vec![0usize; k]; k];
        for (j, &tj) in t.iter().enumerate() {
            let row = &probs[j * k..(j + 1) * k];
            let arg = (0..k)
                .max_by(|&x, &y| row[x].total_cmp(&row[y]))
                .unwrap_or(0);
            cm[tj][arg] += 1;
        }
        let right: usize = (0..k).map(|c| cm[c][c]).sum();
        let per: serde_json::Map<String, serde_json::Value> = (0..k)
            .map(|c| {
                let n: usize = cm[c].iter().sum();
                let v = if n > 0 {
                    json!(cm[c][c] as f64 / n as f64)
                } else {
                    json!(null)
                };
                (l[c].clone(), v)
            })
            .collect();
        r["accuracy"] = json!(right as f64 / nv as f64);
        r["per_class_accuracy"] = json!(per);
        r["confusion"] = json!(cm);
        r["labels"] = json!(l);
        text.push("terrain (rows true, columns predicted):".into());
        text.push(format!(
            "  {:9} {}   accuracy",
            "",
            l.iter().map(|x| format!("{x:>8}")).collect::<String>()
        ));
        for c in 0..k {
            let n: usize = cm[c].iter().sum();
            text.push(format!(
                "  {:9} {}   {}",
                l[c],
                cm[c].iter().map(|v| format!("{v:>8}")).collect::<String>(),
                if n > 0 {
                    format!("{:.3}", cm[c][c] as f64 / n as f64)
                } else {
                    "-".into()
                }
            ));
        }
        text.push(format!(
            "  overall accuracy {:.3}",
            right as f64 / nv as f64
        ));
        std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
        let png = a.out.join("confusion.png");
        confusion_png(
            &png,
            &cm,
            l,
            &format!("RS-Net terrain, {} split", a.split.join(",")),
        )?;
        r["confusion_png"] = json!(png.display().to_string());
    }
    if let Some(f) = &p.friction {
        let err = |range: std::ops::Range<usize>| -> Option<f64> {
            let v: Vec<f64> = range
                .filter_map(|j| ds.samples[all[j]].mu.map(|mu| (f[j] - mu).abs() as f64))
                .collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        if let Some(e) = err(0..nv) {
            r["friction_mae"] = json!(e);
            text.push(format!("friction MAE: {e:.4}"));
        }
        if let Some(e) = err(nv..all.len()) {
            r["friction_mae_heldout"] = json!(e);
            text.push(format!("friction MAE (held-out classes): {e:.4}"));
        }
    }
    if !ho.is_empty() {
        let (hm, _) = mean_std(&mse[nv..]);
        r["heldout_mse_mean"] = json!(hm);
        text.push(format!("held-out classes spectral MSE: {hm:.5}"));
        if let Some(st) = &ood {
            let sc = (0..all.len())
                .map(|j| st.score(p.xf_stats(j)))
                .collect::<Result<Vec<f32>>>()?;
            let au = auroc(&sc[..nv], &sc[nv..]);
            let mut per = serde_json::Map::new();
            let mut classes: Vec<&str> = ho.iter().map(|&i| ds.samples[i].class.as_str()).collect();
            classes.dedup();
            for c in classes {
                let pos: Vec<f32> = (nv..all.len())
                    .filter(|&j| ds.samples[all[j]].class == c)
                    .map(|j| sc[j])
                    .collect();
                per.insert(c.to_string(), json!(auroc(&sc[..nv], &pos)));
            }
            r["ood_auroc"] = json!(au);
            r["ood_auroc_per_class"] = json!(per);
            text.push(format!(
                "OOD score AUROC ({} vs held-out): {au:.3}",
                a.split.join(",")
            ));
        }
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

/// A confusion-matrix heat map (row-normalised colour, counts written in each cell).
pub fn confusion_png(path: &Path, cm: &[Vec<usize>], labels: &[String], title: &str) -> Result<()> {
    use plotters::prelude::*;
    crate::plot::ensure_fonts();
    let k = cm.len();
    let cell = 70u32;
    let (left, top) = (110u32, 60u32);
    let (w, h) = (left + cell * k as u32 + 20, top + cell * k as u32 + 80);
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
        for (i, row) in cm.iter().enumerate() {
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
