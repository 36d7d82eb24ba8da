//! `rsnet infer`: spectra (and terrain class, friction, OOD score) for image files: one
//! human line each on a terminal, one JSON line each when piped, with `--json`, or into
//! `--output FILE.jsonl`.

use super::common::EngineArgs;
use crate::engine::BatchOutputs;
use crate::error::{Error, Result};
use crate::ood::OodStats;
use crate::preprocess::load_image;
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

/// The JSON of result `i` of a batch (every field but what names the input), with the same
/// f32 numbers as `rsnet infer`'s lines: one [`Record`] serialises both.
pub(crate) fn result_json(
    out: &crate::engine::BatchOutputs,
    i: usize,
    labels: &Option<Vec<String>>,
    trained: bool,
    ood: &Option<crate::ood::OodStats>,
) -> Result<serde_json::Value> {
    let rec = Record::new(
        Path::new(""),
        out,
        i,
        trained,
        labels.as_deref(),
        ood.as_ref(),
    )?;
    let mut v: serde_json::Value =
        serde_json::from_str(&rec.json()).map_err(|e| Error::Other(format!("result JSON: {e}")))?;
    if let Some(m) = v.as_object_mut() {
        m.remove("image");
    }
    Ok(v)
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

/// One image's result: the JSON line's fields, in the order they are printed (the spectrum
/// last, so the start of a line stays readable).
#[derive(serde::Serialize)]
struct Record<'a> {
    image: String,
    backend: &'static str,
    trained: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    terrain: Option<Terrain<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    friction: Option<f32>,
    /// The conservative bound μ_lo (`crate::friction_bound`), when the weights carry one.
    #[serde(skip_serializing_if = "Option::is_none")]
    friction_lo: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ood: Option<Ood>,
    spectrum: &'a [f32],
}

#[derive(serde::Serialize)]
struct Terrain<'a> {
    label: &'a str,
    /// Class name → probability, in the head's class order.
    #[serde(serialize_with = "serialize_probabilities")]
    probabilities: (&'a [String], &'a [f32]),
}

fn serialize_probabilities<S: serde::Serializer>(
    p: &(&[String], &[f32]),
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    s.collect_map(p.0.iter().zip(p.1))
}

#[derive(serde::Serialize)]
struct Ood {
    score: f32,
    train_p99: f64,
    outlier: bool,
}

impl<'a> Record<'a> {
    fn new(
        path: &Path,
        out: &'a BatchOutputs,
        i: usize,
        trained: bool,
        labels: Option<&'a [String]>,
        ood: Option<&OodStats>,
    ) -> Result<Record<'a>> {
        let terrain = match (out.terrain_probs(i), out.terrain_class(i), labels) {
            (Some(probs), Some(k), Some(labels)) => Some(Terrain {
                label: &labels[k],
                probabilities: (labels, probs),
            }),
            _ => None,
        };
        let ood = match ood {
            Some(st) => {
                let score = st.score(out.xf_stats(i))?;
                Some(Ood {
                    score,
                    train_p99: st.train_p99,
                    outlier: f64::from(score) > st.train_p99,
                })
            }
            None => None,
        };
        Ok(Record {
            image: path.display().to_string(),
            backend: out.backend.name(),
            trained,
            terrain,
            friction: out.friction(i),
            friction_lo: out.friction_lo(i),
            ood,
            spectrum: out.spectrum(i),
        })
    }

    /// The predicted class and its probability.
    fn top_class(&self) -> Option<(&str, f32)> {
        let t = self.terrain.as_ref()?;
        let k = t.probabilities.0.iter().position(|l| l == t.label)?;
        Some((t.label, t.probabilities.1[k]))
    }

    /// The JSON line (f32 values printed as f32: `0.05`, not `0.05000000074505806`).
    fn json(&self) -> String {
        serde_json::to_string(self).expect("plain data")
    }

    /// One line for a person: file, class and its probability, μ, OOD verdict, the
    /// spectrum's range, its visible and near-infrared means and its shape.
    fn summary(&self) -> String {
        let mut parts = vec![];
        if let Some((label, p)) = self.top_class() {
            parts.push(format!("{label} (p {p:.2})"));
        }
        if let Some(mu) = self.friction {
            parts.push(self.friction_lo.map_or(format!("μ {mu:.2}"), |lo| {
                format!("μ {mu:.2} (μ_lo {lo:.2})")
            }));
        }
        if let Some(o) = &self.ood {
            let verdict = if o.outlier {
                "OUTLIER, above"
            } else {
                "in distribution, p99"
            };
            parts.push(format!("OOD {:.2} ({verdict} {:.2})", o.score, o.train_p99));
        }
        let (lo, hi) = self
            .spectrum
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
        parts.push(format!(
            "spectrum {lo:.3}–{hi:.3} ({})",
            crate::spectrum::Shape::of(self.spectrum).summary()
        ));
        let untrained = if self.trained {
            ""
        } else {
            "  [untrained weights: not meaningful]"
        };
        format!("{}: {}{untrained}", self.image, parts.join(", "))
    }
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
