//! `rsnet finetune`: retrains one task head (terrain or friction) on the spectra the frozen
//! network predicts for a dataset's patches (paper §III-A), without PyTorch, and writes new
//! weights with that head replaced.

use super::BackendArg;
use crate::dataset::Dataset;
use crate::error::Result;
use crate::finetune::{finetune, select_rows, FinetuneConfig, FinetuneRequest};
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

impl From<Task> for crate::finetune::Task {
    fn from(t: Task) -> Self {
        match t {
            Task::Terrain => crate::finetune::Task::Terrain,
            Task::Friction => crate::finetune::Task::Friction,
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
    #[command(flatten)]
    gpu: super::common::GpuArgs,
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
    // Hyper-parameters first: a NaN learning rate is refused before any file is read.
    FinetuneConfig {
        epochs: a.epochs,
        batch: a.batch,
        lr: a.lr,
        patience: a.patience,
        seed: a.seed,
    }
    .validate()?;
    crate::finetune::check_val_frac(a.val_frac)?;
    let ds = Dataset::open(&a.data)?;
    let wa = super::common::WeightsArgs {
        weights: a.weights.clone(),
        labels: None,
    };
    let weights = wa.load()?;
    let req = FinetuneRequest {
        task: a.task.into(),
        batch: 16,
        config: FinetuneConfig {
            epochs: a.epochs,
            batch: a.batch,
            lr: a.lr,
            patience: a.patience,
            seed: a.seed,
        },
    };
    let task = req.task.name();
    let sel = select_rows(&ds, req.task, a.labels.as_deref(), a.val_frac, a.seed)?;
    eprintln!(
        "rsnet: finetune {task} head on {} train / {} val patches ({}); classes {}",
        sel.train.len(),
        sel.val.len(),
        sel.split_note,
        sel.labels.join(",")
    );
    let mut engine =
        super::common::open_engine_gpu(weights, a.backend, crate::cpu::Precision::F32, a.gpu)?;
    let spectra_bar = super::common::progress_bar(
        (sel.train.len() + sel.val.len()) as u64,
        "spectra",
        "patches",
    );
    let train_bar = indicatif::ProgressBar::new(a.epochs as u64);
    train_bar.set_style(
        indicatif::ProgressStyle::with_template("train {bar:40} epoch {pos}/{len} {msg}")
            .expect("template"),
    );
    let out = finetune(
        &mut engine,
        &ds,
        &sel,
        &req,
        Some(&|n| spectra_bar.inc(n as u64)),
        |_, vl, vm| {
            spectra_bar.finish_and_clear();
            train_bar.set_message(format!("val loss {vl:.4} metric {vm:.4}"));
            train_bar.inc(1);
        },
    )?;
    train_bar.finish_and_clear();
    for n in &out.notes {
        eprintln!("rsnet: {n}");
    }
    crate::weights::save(&a.output, &out.weights, a.f16)?;
    println!(
        "{}",
        json!({"output": a.output.display().to_string(), "task": task,
               "labels": if a.task == Task::Terrain { json!(sel.labels) } else { json!(null) },
               "report": out.report})
    );
    Ok(())
}
