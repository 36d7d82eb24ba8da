//! `rsnet infer`: spectra (and terrain class, friction, OOD score) for image files: one
//! human line each on a terminal, one JSON line each when piped, with `--json`, or into
//! `--output FILE.jsonl`.

use super::common::EngineArgs;
use crate::error::{Error, Result};
use crate::ood::OodStats;
use crate::preprocess::load_image;
use crate::record::Record;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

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
    /// Print one JSON line per image on stdout (the default when stdout is not a terminal
    /// and there is no --output).
    #[arg(long, conflicts_with = "summary")]
    json: bool,
    /// Print one human-readable line per image on stdout (the default on a terminal and
    /// with --output).
    #[arg(long)]
    summary: bool,
    /// Also write the JSON lines into this file (its folder is created; the file is written
    /// atomically when the run ends).
    #[arg(long, short = 'o', value_name = "FILE.jsonl")]
    output: Option<PathBuf>,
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

/// Runs `rsnet infer`.
pub fn run(a: Args) -> Result<()> {
    if a.bag.bag.is_some() {
        return super::ros::infer_bag(&a.engine, a.batch, a.plot.as_deref(), &a.bag);
    }
    let weights = a.engine.weights.load()?;
    let mut engine = a.engine.open_weights(weights)?;
    if let Some(d) = &a.plot {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    let labels = engine.weights().meta.labels.clone();
    let trained = engine.weights().meta.trained;
    let ood = OodStats::from_meta(&engine.weights().meta)?;
    let mut sink = Sink::new(&a)?;
    let bar = super::common::progress_bar(a.images.len() as u64, "", "patches");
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
        for (i, p) in paths.iter().enumerate() {
            let rec = Record::new(p, &out, i, trained, labels.as_deref(), ood.as_ref())?;
            bar.suspend(|| sink.write(&rec))?;
            if let Some(d) = &a.plot {
                // Numbered by position on the command line, also when an earlier image failed.
                let k = chunk.iter().position(|q| q == *p).unwrap_or(i);
                plot_spectrum(d, chunk_i * a.batch as usize + k, p, &rec, &imgs[i])?;
            }
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    sink.finish()?;
    if failures > 0 {
        return Err(Error::Other(format!(
            "{failures} of {} images could not be read",
            a.images.len()
        )));
    }
    Ok(())
}

/// Writes `DIR/NNNN_<stem>.spectrum.png`: the spectrum against wavelength, titled with the
/// image, beside the patch itself and what the heads say about it (class, μ, the OOD
/// verdict, the spectrum's shape).
fn plot_spectrum(
    dir: &Path,
    index: usize,
    path: &Path,
    rec: &Record,
    patch: &crate::preprocess::Rgb8,
) -> Result<()> {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let file = dir.join(format!("{index:04}_{stem}.spectrum.png"));
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| rec.image.clone());
    let mut lines = vec![];
    if let Some((label, p)) = rec.top_class() {
        lines.push(format!("class: {label} (p {p:.2})"));
    }
    if let Some(mu) = rec.friction {
        lines.push(format!("friction μ: {mu:.2}"));
        if let Some(lo) = rec.friction_lo {
            lines.push(format!("conservative μ_lo: {lo:.2}"));
        }
    }
    if let Some(o) = &rec.ood {
        lines.push(format!("OOD score {:.2}", o.score));
        lines.push(if o.outlier {
            format!("OUT OF DISTRIBUTION (> p99 {:.2})", o.train_p99)
        } else {
            format!("in distribution (≤ p99 {:.2})", o.train_p99)
        });
    }
    let shape = crate::spectrum::Shape::of(rec.spectrum);
    lines.push(format!("VIS mean {:.3}", shape.visible));
    lines.push(format!("NIR mean {:.3}", shape.nir));
    lines.push(format!("shape: {}", shape.kind.describe()));
    if !rec.trained {
        lines.push("UNTRAINED weights: not meaningful".into());
    }
    crate::plot::spectrum_card_png(
        &file,
        &format!("{name}: predicted spectrum"),
        rec.spectrum,
        Some(patch),
        &lines,
    )
}

/// Where results go: stdout (JSON lines or human lines) and the `--output` file.
struct Sink {
    stdout_json: bool,
    file: Option<crate::io::AtomicFile>,
}

impl Sink {
    fn new(a: &Args) -> Result<Sink> {
        let piped = !std::io::stdout().is_terminal();
        if let Some(dir) = a.output.as_deref().and_then(Path::parent) {
            if !dir.as_os_str().is_empty() {
                std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
            }
        }
        Ok(Sink {
            stdout_json: a.json || (piped && !a.summary && a.output.is_none()),
            file: a
                .output
                .as_deref()
                .map(crate::io::AtomicFile::create)
                .transpose()?,
        })
    }

    fn write(&mut self, rec: &Record) -> Result<()> {
        let json = rec.json();
        if let Some(f) = &mut self.file {
            f.write_all(json.as_bytes())?;
            f.write_all(b"\n")?;
        }
        let line = if self.stdout_json {
            json
        } else {
            rec.summary()
        };
        writeln!(std::io::stdout().lock(), "{line}")
            .map_err(|e| Error::Other(format!("writing stdout: {e}")))
    }

    /// Publishes the `--output` file (also after unreadable images: it holds the others).
    fn finish(&mut self) -> Result<()> {
        match self.file.take() {
            Some(f) => f.commit(),
            None => Ok(()),
        }
    }
}
