//! `rsnet finetune`: retrains one task head (terrain or friction) on the spectra the frozen
//! network predicts for a dataset's patches (paper §III-A), without PyTorch, and writes new
//! weights with that head replaced.

use super::BackendArg;
use crate::error::{Error, Result};
use crate::finetune::{predict, random_split, train_head, Dataset, FinetuneConfig, Targets};
use crate::model::config::BANDS;
use serde_json::json;
use std::path::PathBuf;

/// Which head to train.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    /// Terrain classes (cross-entropy, softmax head).
    Terrain,
    /// Friction coefficient μ (L1, scalar head).
    Friction,
}

impl Task {
    /// "terrain" or "friction".
    pub fn name(self) -> &'static str {
        match self {
            Task::Terrain => "terrain",
            Task::Friction => "friction",
        }
    }
}

/// Arguments of `rsnet finetune`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Weights whose network stays frozen (default: the bundled weights).
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// Dataset directory (index.csv + spectra.f32 + images).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Which head to train.
    #[arg(long, value_enum)]
    task: Task,
    /// Classes to use, in head order (terrain: the new head's labels, rows of any split whose
    /// class is listed are used; friction: restricts the rows). Default: every class of the
    /// train and val rows, sorted.
    #[arg(long, value_name = "A,B,C", value_delimiter = ',')]
    labels: Option<Vec<String>>,
    /// Output weights file.
    #[arg(short, long, value_name = "OUT")]
    output: PathBuf,
    /// Backend for the frozen network: auto, cpu or gpu.
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    backend: BackendArg,
    /// Most epochs.
    #[arg(long, default_value_t = 200)]
    epochs: usize,
    /// Early stopping: epochs without a better validation loss.
    #[arg(long, default_value_t = 15)]
    patience: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f32,
    /// Minibatch size.
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Seed (head initialisation, minibatch order, and the split when the dataset has none).
    #[arg(long, default_value_t = 0)]
    seed: u32,
    /// Validation fraction when the selected rows lack a train/val split.
    #[arg(long, default_value_t = 0.3)]
    val_frac: f32,
    /// Store tensors as f16.
    #[arg(long)]
    f16: bool,
}

/// Runs `rsnet finetune`.
pub fn run(a: Args) -> Result<()> {
    let cfg = FinetuneConfig {
        epochs: a.epochs,
        batch: a.batch,
        lr: a.lr,
        patience: a.patience,
        seed: a.seed,
    };
    cfg.validate()?;
    crate::finetune::check_val_frac(a.val_frac)?;
    let ds = Dataset::open(&a.data)?;
    let wa = super::common::WeightsArgs {
        weights: a.weights.clone(),
        labels: None,
    };
    let weights = wa.load()?;
    // Rows and classes.
    let in_tv = |i: &usize| matches!(ds.samples[*i].split.as_str(), "train" | "val");
    let labels: Vec<String> = match &a.labels {
        Some(l) => {
            if l.iter().any(|s| s.trim().is_empty()) {
                return Err(Error::Other("--labels: a label is empty".into()));
            }
            for c in l {
                if !ds.samples.iter().any(|s| &s.class == c) {
                    return Err(Error::Other(format!(
                        "--labels: class {} has no rows in {}",
                        crate::error::quote(c),
                        a.data.display()
                    )));
                }
            }
            l.clone()
        }
        None => {
            let mut v: Vec<String> = (0..ds.len())
                .filter(in_tv)
                .map(|i| ds.samples[i].class.clone())
                .collect();
            v.sort();
            v.dedup();
            v
        }
    };
    let rows: Vec<usize> = (0..ds.len())
        .filter(|i| labels.contains(&ds.samples[*i].class) && (a.labels.is_some() || in_tv(i)))
        .filter(|i| a.task == Task::Terrain || ds.samples[*i].mu.is_some())
        .collect();
    if rows.len() < 2 {
        return Err(Error::Other(format!(
            "dataset {}: {} usable rows for the {} head (need at least 2)",
            a.data.display(),
            rows.len(),
            a.task.name()
        )));
    }
    if a.task == Task::Terrain && labels.len() < 2 {
        return Err(Error::Other(
            "a terrain head needs at least 2 classes".into(),
        ));
    }
    let tr: Vec<usize> = rows
        .iter()
        .copied()
        .filter(|&i| ds.samples[i].split == "train")
        .collect();
    let va: Vec<usize> = rows
        .iter()
        .copied()
        .filter(|&i| ds.samples[i].split == "val")
        .collect();
    let (tr, va, split_note) = if tr.is_empty() || va.is_empty() {
        let (t, v) = random_split(rows.len(), a.val_frac, a.seed);
        (
            t.iter().map(|&j| rows[j]).collect::<Vec<_>>(),
            v.iter().map(|&j| rows[j]).collect::<Vec<_>>(),
            format!(
                "seeded {:.0}/{:.0} split of the selected rows",
                100.0 * (1.0 - a.val_frac),
                100.0 * a.val_frac
            ),
        )
    } else {
        (tr, va, "the dataset's train/val split".to_string())
    };
    eprintln!(
        "rsnet: finetune {} head on {} train / {} val patches ({split_note}); classes {}",
        a.task.name(),
        tr.len(),
        va.len(),
        crate::error::quote_list(&labels)
    );
    // Spectra from the frozen network.
    let mut engine = super::common::open_engine(weights, a.backend)?;
    let all: Vec<usize> = tr.iter().chain(&va).copied().collect();
    let bar = super::common::progress_bar(all.len() as u64, "spectra", "patches");
    let p = predict(&mut engine, &ds, &all, 16, Some(&|n| bar.inc(n as u64)))?;
    bar.finish_and_clear();
    let nt = tr.len();
    let targets = |idx: &[usize]| -> Targets {
        match a.task {
            Task::Terrain => Targets::Classes {
                y: idx
                    .iter()
                    .map(|&i| {
                        labels
                            .iter()
                            .position(|l| *l == ds.samples[i].class)
                            .expect("selected rows have a listed class")
                    })
                    .collect(),
                k: labels.len(),
            },
            Task::Friction => Targets::Values(
                idx.iter()
                    .map(|&i| ds.samples[i].mu.expect("selected rows have mu"))
                    .collect(),
            ),
        }
    };
    let bar = indicatif::ProgressBar::new(a.epochs as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("train {bar:40} epoch {pos}/{len} {msg}")
            .expect("template"),
    );
    let (head, report) = train_head(
        &p.spectra[..nt * BANDS],
        &targets(&tr),
        &p.spectra[nt * BANDS..],
        &targets(&va),
        &cfg,
        |_, vl, vm| {
            bar.set_message(format!("val loss {vl:.4} metric {vm:.4}"));
            bar.inc(1);
        },
    )?;
    bar.finish_and_clear();
    let mut w = engine.weights().clone();
    match a.task {
        Task::Terrain => {
            w.params.terrain = Some(head);
            w.meta.labels = Some(labels.clone());
            // The OOD statistics describe the classes the head knows: refit them on the
            // training rows for the new classes (the frozen backbone's features are unchanged).
            let Targets::Classes { y, .. } = targets(&tr) else {
                unreachable!("terrain targets are classes")
            };
            let feats = &p.xf_stats[..nt * crate::model::config::XF_STATS];
            match crate::ood::OodStats::fit(feats, &y, labels.clone(), 0.99) {
                Ok(st) => {
                    eprintln!(
                        "rsnet: OOD statistics refitted on the {nt} training patches (k = {}, p99 {:.2})",
                        st.k, st.train_p99
                    );
                    w.meta.extra.insert(
                        crate::ood::META_KEY.to_string(),
                        serde_json::to_string(&st).expect("statistics serialise"),
                    );
                }
                Err(e) => {
                    eprintln!("rsnet: warning: the new weights carry no OOD statistics ({e})");
                    w.meta.extra.remove(crate::ood::META_KEY);
                }
            }
        }
        Task::Friction => w.params.friction = Some(head),
    }
    let task = a.task.name();
    w.meta.source = format!(
        "{}; {task} head fine-tuned by rsnet finetune on {}",
        w.meta.source,
        a.data.display()
    );
    w.meta.extra.insert(
        format!("finetune_{task}"),
        serde_json::to_string(&report).expect("report serialises"),
    );
    crate::weights::save(&a.output, &w, a.f16)?;
    println!(
        "{}",
        json!({"output": a.output.display().to_string(), "task": task,
               "labels": if a.task == Task::Terrain { json!(labels) } else { json!(null) }, "report": report})
    );
    Ok(())
}
