//! `rsnet infer`: spectra (and terrain class, friction) for image files, one JSON line each.

use super::common::{open_engine, EngineArgs};
use crate::error::{Error, Result};
use crate::preprocess::load_image;
use serde_json::json;
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `rsnet infer`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    engine: EngineArgs,
    /// Patches per batch.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=4096))]
    batch: u32,
    /// Write a PNG plot of each spectrum into this directory.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    bag: super::ros::BagArgs,
    /// PNG or JPEG patches (any size; each is resized to the network input).
    #[arg(
        required_unless_present = "bag",
        conflicts_with = "bag",
        value_name = "IMAGE"
    )]
    images: Vec<PathBuf>,
}

/// The JSON of result `i` of a batch (every field but what names the input).
pub(crate) fn result_json(
    out: &crate::engine::BatchOutputs,
    i: usize,
    labels: &Option<Vec<String>>,
    trained: bool,
    ood: &Option<crate::ood::OodStats>,
) -> Result<serde_json::Value> {
    let mut obj = json!({
        "backend": out.backend.name(),
        "trained": trained,
        "spectrum": out.spectrum(i),
    });
    if let (Some(probs), Some(labels)) = (out.terrain_probs(i), labels) {
        let k = out.terrain_class(i).expect("non-empty head");
        let map: serde_json::Map<String, serde_json::Value> = labels
            .iter()
            .zip(probs)
            .map(|(l, p)| (l.clone(), json!(p)))
            .collect();
        obj["terrain"] = json!({"label": labels[k], "probabilities": map});
    }
    if let Some(mu) = out.friction(i) {
        obj["friction"] = json!(mu);
    }
    if let Some(st) = ood {
        let score = st.score(out.xf_stats(i))?;
        obj["ood"] = json!({"score": score, "train_p99": st.train_p99, "outlier": f64::from(score) > st.train_p99});
    }
    Ok(obj)
}

/// Runs `rsnet infer`.
pub fn run(a: Args) -> Result<()> {
    if a.bag.bag.is_some() {
        return super::ros::infer_bag(&a.engine, a.batch, a.plot.as_deref(), &a.bag);
    }
    let weights = a.engine.weights.load()?;
    let mut engine = open_engine(weights, a.engine.backend)?;
    if let Some(d) = &a.plot {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    let labels = engine.weights().meta.labels.clone();
    let trained = engine.weights().meta.trained;
    let ood = crate::ood::OodStats::from_meta(&engine.weights().meta)?;
    let bar = super::common::progress_bar(a.images.len() as u64, "", "patches");
    let stdout = std::io::stdout();
    let mut failures = 0usize;
    for (chunk_i, chunk) in a.images.chunks(a.batch as usize).enumerate() {
        let mut imgs = Vec::new();
        let mut paths = Vec::new();
        for p in chunk {
            match load_image(p) {
                Ok(i) => {
                    imgs.push(i);
                    paths.push(p);
                }
                Err(e) => {
                    bar.suspend(|| eprintln!("rsnet: error: {e}"));
                    failures += 1;
                }
            }
        }
        if imgs.is_empty() {
            bar.inc(chunk.len() as u64);
            continue;
        }
        let out = engine.run_images(&imgs)?;
        let mut lock = stdout.lock();
        for (i, p) in paths.iter().enumerate() {
            let mut obj = result_json(&out, i, &labels, trained, &ood)?;
            obj["image"] = json!(p.display().to_string());
            writeln!(lock, "{obj}").map_err(|e| Error::Other(format!("writing stdout: {e}")))?;
            if let Some(d) = &a.plot {
                let stem = p
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let file = d.join(format!(
                    "{:04}_{stem}.spectrum.png",
                    chunk_i * a.batch as usize + i
                ));
                let title = format!(
                    "{} — predicted spectrum{}",
                    p.display(),
                    if trained { "" } else { " (untrained weights)" }
                );
                crate::plot::spectra_png(&file, &title, &[("", out.spectrum(i))])?;
            }
        }
        drop(lock);
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    if failures > 0 {
        return Err(Error::Other(format!(
            "{failures} of {} images could not be read",
            a.images.len()
        )));
    }
    Ok(())
}
