//! Datasets on disk and task-head training without PyTorch (paper §III-A: the task head is
//! retrained per task on the spectra of the frozen network).
//!
//! A dataset is a directory with `index.csv` (header with at least `file,class,split,mu`;
//! `file` relative to the directory or absolute; `split` is `train`, `val` or `heldout`)
//! and `spectra.f32`, little-endian f32 `[N, 1550]` in the rows' order (`python/make_dataset.py`
//! writes both). [`Dataset::open`] checks it; [`predict`] runs the engine over it;
//! [`train_head`] fits a `1550 → 512 → 128 → K` GELU head with Adam and early stopping.

use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::model::config::BANDS;
use crate::model::params::{Head, Linear};
use crate::preprocess::load_image;
use crate::rng::{fnv1a32, hash4, unit_f32};
use std::path::{Path, PathBuf};

/// One row of `index.csv`.
#[derive(Clone, Debug)]
pub struct Sample {
    /// The patch image (resolved against the dataset directory).
    pub file: PathBuf,
    /// Class name.
    pub class: String,
    /// `train`, `val` or `heldout` (other values are kept as written).
    pub split: String,
    /// Friction coefficient, when the row has one.
    pub mu: Option<f32>,
}

/// A dataset directory: samples and their target spectra.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The directory.
    pub dir: PathBuf,
    /// Rows of `index.csv`.
    pub samples: Vec<Sample>,
    spectra: Vec<f32>,
}

fn ds_err(dir: &Path, msg: impl std::fmt::Display) -> Error {
    Error::Other(format!("dataset {}: {msg}", dir.display()))
}

/// Splits one CSV line (RFC 4180 quoting: `"a,b"`, `""` for a quote).
fn csv_fields(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

impl Dataset {
    /// Reads and checks `dir/index.csv` and `dir/spectra.f32`.
    pub fn open(dir: &Path) -> Result<Dataset> {
        let index = dir.join("index.csv");
        if !index.is_file() {
            return Err(ds_err(
                dir,
                "no index.csv (expected columns file,class,split,mu; see data/README.md)",
            ));
        }
        let text = crate::io::read_text_limited(&index, &crate::io::DATASET_INDEX)?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header = csv_fields(
            lines
                .next()
                .ok_or_else(|| ds_err(dir, "index.csv is empty"))?,
        );
        let col = |name: &str| header.iter().position(|h| h.trim() == name);
        let (fc, cc, sc) = match (col("file"), col("class"), col("split")) {
            (Some(f), Some(c), Some(s)) => (f, c, s),
            _ => {
                return Err(ds_err(
                    dir,
                    format!(
                        "index.csv header ({}) lacks file, class or split",
                        crate::error::quote_list(&header)
                    ),
                ))
            }
        };
        let mc = col("mu");
        let mut samples = Vec::new();
        for (n, line) in lines.enumerate() {
            if n >= MAX_ROWS {
                return Err(ds_err(
                    dir,
                    format!("index.csv has more than {MAX_ROWS} rows"),
                ));
            }
            let f = csv_fields(line);
            let get = |c: usize| {
                f.get(c).map(|s| s.trim().to_string()).ok_or_else(|| {
                    ds_err(
                        dir,
                        format!(
                            "index.csv row {} has {} fields, header has {}",
                            n + 2,
                            f.len(),
                            header.len()
                        ),
                    )
                })
            };
            let mu = match mc {
                Some(c) => {
                    let v = get(c)?;
                    if v.is_empty() {
                        None
                    } else {
                        let mu = v.parse::<f32>().map_err(|_| {
                            ds_err(
                                dir,
                                format!(
                                    "index.csv row {}: mu {} is not a number",
                                    n + 2,
                                    crate::error::quote(&v)
                                ),
                            )
                        })?;
                        if !(mu.is_finite() && mu >= 0.0) {
                            return Err(ds_err(
                                dir,
                                format!(
                                    "index.csv row {}: mu {mu} is not a finite number >= 0",
                                    n + 2
                                ),
                            ));
                        }
                        Some(mu)
                    }
                }
                None => None,
            };
            samples.push(Sample {
                file: dir.join(get(fc)?),
                class: get(cc)?,
                split: get(sc)?,
                mu,
            });
        }
        if samples.is_empty() {
            return Err(ds_err(dir, "index.csv has no rows"));
        }
        let sp = dir.join("spectra.f32");
        let (mut f, have) = crate::io::open_limited(&sp, &crate::io::DATASET_SPECTRA)?;
        let want = (samples.len() as u64) * (BANDS as u64) * 4;
        if have != want {
            return Err(ds_err(
                dir,
                format!(
                    "spectra.f32 has {have} bytes; {} rows × {BANDS} bands × 4 bytes = {want} (wrong spectrum size?)",
                    samples.len()
                ),
            ));
        }
        // Every image is there before the (large) spectra are read.
        for (n, smp) in samples.iter().enumerate() {
            if !smp.file.is_file() {
                return Err(ds_err(
                    dir,
                    format!(
                        "index.csv row {}: image {} is not a file",
                        n + 2,
                        smp.file.display()
                    ),
                ));
            }
        }
        // Read straight into the f32 buffer: the file is held once, never as bytes and floats.
        let mut spectra = vec![0f32; samples.len() * BANDS];
        std::io::Read::read_exact(&mut f, bytemuck::cast_slice_mut(&mut spectra))
            .map_err(|e| Error::io(&sp, e))?;
        for v in spectra.iter_mut() {
            *v = f32::from_bits(u32::from_le(v.to_bits()));
        }
        if let Some(i) = spectra.iter().position(|v| !v.is_finite()) {
            return Err(ds_err(
                dir,
                format!("spectra.f32: value {i} (row {}) is not finite", i / BANDS),
            ));
        }
        Ok(Dataset {
            dir: dir.to_path_buf(),
            samples,
            spectra,
        })
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are no rows (never true for an opened dataset).
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Row `i`'s target spectrum (1550 values).
    pub fn spectrum(&self, i: usize) -> &[f32] {
        &self.spectra[i * BANDS..(i + 1) * BANDS]
    }

    /// Indices of the rows whose split is one of `splits`.
    pub fn indices(&self, splits: &[&str]) -> Vec<usize> {
        (0..self.len())
            .filter(|&i| splits.contains(&self.samples[i].split.as_str()))
            .collect()
    }
}

/// Engine outputs over dataset rows, in the order asked for.
#[derive(Clone, Debug, Default)]
pub struct Predictions {
    /// Spectra, `n × 1550`.
    pub spectra: Vec<f32>,
    /// Terrain probabilities, `n × k`, when the weights have a terrain head.
    pub probs: Option<Vec<f32>>,
    /// Terrain classes (k).
    pub k: usize,
    /// Friction, when the weights have a friction head.
    pub friction: Option<Vec<f32>>,
    /// x_f texture statistics (the OOD score's input), `n × XF_STATS`.
    pub xf_stats: Vec<f32>,
}

impl Predictions {
    /// Row `j`'s predicted spectrum.
    pub fn spectrum(&self, j: usize) -> &[f32] {
        &self.spectra[j * BANDS..(j + 1) * BANDS]
    }
    /// Row `j`'s x_f texture statistics.
    pub fn xf_stats(&self, j: usize) -> &[f32] {
        use crate::model::config::XF_STATS;
        &self.xf_stats[j * XF_STATS..(j + 1) * XF_STATS]
    }
}

/// Runs the engine over rows `idx` in batches of `batch`; `progress` is told how many
/// patches each batch finished (a progress bar, say).
pub fn predict(
    engine: &mut Engine,
    ds: &Dataset,
    idx: &[usize],
    batch: usize,
    progress: Option<&dyn Fn(usize)>,
) -> Result<Predictions> {
    let mut p = Predictions::default();
    for chunk in idx.chunks(batch.max(1)) {
        let imgs = chunk
            .iter()
            .map(|&i| load_image(&ds.samples[i].file))
            .collect::<Result<Vec<_>>>()?;
        let out = engine.run_images(&imgs)?;
        for j in 0..out.len() {
            p.spectra.extend_from_slice(out.spectrum(j));
            p.xf_stats.extend_from_slice(out.xf_stats(j));
            if let Some(pr) = out.terrain_probs(j) {
                p.k = pr.len();
                p.probs.get_or_insert_with(Vec::new).extend_from_slice(pr);
            }
            if let Some(m) = out.friction(j) {
                p.friction.get_or_insert_with(Vec::new).push(m);
            }
        }
        if let Some(tick) = progress {
            tick(chunk.len());
        }
    }
    Ok(p)
}

/// What a head is trained for.
#[derive(Clone, Debug, PartialEq)]
pub enum Targets {
    /// Class indices in `0..k` (cross-entropy; the metric is accuracy).
    Classes {
        /// One index per sample.
        y: Vec<usize>,
        /// Number of classes.
        k: usize,
    },
    /// Scalars (L1; the metric is mean absolute error).
    Values(Vec<f32>),
}

impl Targets {
    fn len(&self) -> usize {
        match self {
            Targets::Classes { y, .. } => y.len(),
            Targets::Values(v) => v.len(),
        }
    }
    fn outputs(&self) -> usize {
        match self {
            Targets::Classes { k, .. } => *k,
            Targets::Values(_) => 1,
        }
    }
    fn subset(&self, idx: &[usize]) -> Targets {
        match self {
            Targets::Classes { y, k } => Targets::Classes {
                y: idx.iter().map(|&i| y[i]).collect(),
                k: *k,
            },
            Targets::Values(v) => Targets::Values(idx.iter().map(|&i| v[i]).collect()),
        }
    }
}

/// Most rows a dataset's `index.csv` may have.
pub const MAX_ROWS: usize = 1 << 20;
/// Most epochs [`FinetuneConfig::validate`] accepts.
pub const MAX_EPOCHS: usize = 100_000;
/// Largest minibatch (its spectra are `batch × 1550` floats).
pub const MAX_BATCH: usize = 4096;
/// Largest Adam learning rate accepted.
pub const MAX_LR: f32 = 1.0;

/// Settings of [`train_head`].
#[derive(Clone, Debug)]
pub struct FinetuneConfig {
    /// Most epochs.
    pub epochs: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: f32,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    /// Seed of the head's initialisation and the minibatch order.
    pub seed: u32,
}

impl Default for FinetuneConfig {
    fn default() -> Self {
        FinetuneConfig {
            epochs: 200,
            batch: 32,
            lr: 1e-3,
            patience: 15,
            seed: 0,
        }
    }
}

impl FinetuneConfig {
    /// Checks every field: `epochs` in 1..=[`MAX_EPOCHS`], `batch` in 1..=[`MAX_BATCH`],
    /// `lr` finite in (0, [`MAX_LR`]], `patience` ≥ 1. [`train_head`] calls it; callers
    /// call it too, before any expensive work.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Input(format!("fine-tuning: {m}")));
        if !(1..=MAX_EPOCHS).contains(&self.epochs) {
            return bad(format!(
                "epochs must be in 1..={MAX_EPOCHS} (got {})",
                self.epochs
            ));
        }
        if !(1..=MAX_BATCH).contains(&self.batch) {
            return bad(format!(
                "batch must be in 1..={MAX_BATCH} (got {})",
                self.batch
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0 && self.lr <= MAX_LR) {
            return bad(format!(
                "learning rate must be finite, > 0 and <= {MAX_LR} (got {})",
                self.lr
            ));
        }
        if self.patience == 0 {
            return bad("patience must be at least 1 epoch (got 0)".into());
        }
        Ok(())
    }
}

/// Checks a validation fraction for [`random_split`]: finite, > 0 and < 1.
pub fn check_val_frac(frac: f32) -> Result<()> {
    if frac.is_finite() && frac > 0.0 && frac < 1.0 {
        Ok(())
    } else {
        Err(Error::Input(format!(
            "fine-tuning: validation fraction must be finite, > 0 and < 1 (got {frac})"
        )))
    }
}

/// What training did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FinetuneReport {
    /// Training samples.
    pub train_n: usize,
    /// Validation samples.
    pub val_n: usize,
    /// Epochs run (early stopping may end before `epochs`).
    pub epochs_run: usize,
    /// Epoch (1-based) whose head is returned (best validation loss; 0: the initial head).
    pub best_epoch: usize,
    /// "accuracy" or "mae".
    pub metric: &'static str,
    /// The metric of the initial (untrained) head on the validation split.
    pub val_metric_before: f32,
    /// The metric of the returned head on the validation split.
    pub val_metric_after: f32,
    /// Validation loss of the initial and of the returned head.
    pub val_loss_before: f32,
    /// Validation loss of the returned head.
    pub val_loss_after: f32,
}

/// A fresh head `1550 → 512 → 128 → k`, initialised like PyTorch's `nn.Linear`
/// (weights and biases uniform in ±1/√in) from the crate's counter generator.
pub fn init_head(k: usize, seed: u32) -> Head {
    let lin = |name: &str, inp: usize, out: usize| {
        let bound = 1.0 / (inp as f32).sqrt();
        let draw = |key: String, n: usize| -> Vec<f32> {
            let id = fnv1a32(&key);
            (0..n)
                .map(|i| (2.0 * unit_f32(hash4(seed, id, i as u32, 0)) - 1.0) * bound)
                .collect()
        };
        Linear {
            weight: draw(format!("{name}.weight"), out * inp),
            out,
            inp,
            bias: draw(format!("{name}.bias"), out),
        }
    };
    Head {
        layers: [
            lin("finetune.0", BANDS, 512),
            lin("finetune.3", 512, 128),
            lin("finetune.6", 128, k),
        ],
    }
}

#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..16 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[inline]
fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (u, v) in y.iter_mut().zip(x) {
        *u += a * v;
    }
}

fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + libm::erff(x * std::f32::consts::FRAC_1_SQRT_2))
}

fn gelu_grad(x: f32) -> f32 {
    let cdf = 0.5 * (1.0 + libm::erff(x * std::f32::consts::FRAC_1_SQRT_2));
    let pdf = (-0.5 * x * x).exp() * 0.398_942_3;
    cdf + x * pdf
}

/// Forward of one layer over a batch: `out[b] = W x[b] + bias`.
fn linear_fwd(l: &Linear, x: &[f32], n: usize, out: &mut Vec<f32>) {
    out.clear();
    out.resize(n * l.out, 0.0);
    for b in 0..n {
        let xb = &x[b * l.inp..(b + 1) * l.inp];
        let ob = &mut out[b * l.out..(b + 1) * l.out];
        for (o, v) in ob.iter_mut().enumerate() {
            *v = l.bias[o] + dot(&l.weight[o * l.inp..(o + 1) * l.inp], xb);
        }
    }
}

/// The head's outputs for `n` spectra (what the engine computes at inference).
pub fn head_forward(h: &Head, x: &[f32], n: usize) -> Vec<f32> {
    let (mut a, mut b) = (Vec::new(), Vec::new());
    linear_fwd(&h.layers[0], x, n, &mut a);
    a.iter_mut().for_each(|v| *v = gelu(*v));
    linear_fwd(&h.layers[1], &a, n, &mut b);
    b.iter_mut().for_each(|v| *v = gelu(*v));
    linear_fwd(&h.layers[2], &b, n, &mut a);
    a
}

/// Loss (mean over samples) and metric of `h` on spectra `x` with targets `t`.
fn evaluate(h: &Head, x: &[f32], t: &Targets) -> (f32, f32) {
    let n = t.len();
    if n == 0 {
        return (f32::NAN, f32::NAN);
    }
    let out = head_forward(h, x, n);
    match t {
        Targets::Classes { y, k } => {
            let (mut loss, mut right) = (0.0f64, 0usize);
            for (b, &yb) in y.iter().enumerate() {
                let o = &out[b * k..(b + 1) * k];
                let m = o.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let lse = m + o.iter().map(|v| (v - m).exp()).sum::<f32>().ln();
                loss += (lse - o[yb]) as f64;
                let arg = (0..*k).max_by(|&i, &j| o[i].total_cmp(&o[j])).unwrap_or(0);
                right += (arg == yb) as usize;
            }
            ((loss / n as f64) as f32, right as f32 / n as f32)
        }
        Targets::Values(v) => {
            let mae = v
                .iter()
                .zip(&out)
                .map(|(a, b)| (a - b).abs() as f64)
                .sum::<f64>()
                / n as f64;
            (mae as f32, mae as f32)
        }
    }
}

struct Adam {
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    t: i32,
}

fn params_mut(h: &mut Head) -> Vec<&mut Vec<f32>> {
    let [a, b, c] = &mut h.layers;
    vec![
        &mut a.weight,
        &mut a.bias,
        &mut b.weight,
        &mut b.bias,
        &mut c.weight,
        &mut c.bias,
    ]
}

/// Trains a head on spectra `x_train` (`n × 1550`) against `y_train`, keeping the head with
/// the best validation loss and stopping after `patience` epochs without improvement
/// (Adam β = 0.9, 0.999, ε = 1e-8; no dropout). `tick` is called once per epoch with the
/// epoch and the validation loss and metric.
pub fn train_head(
    x_train: &[f32],
    y_train: &Targets,
    x_val: &[f32],
    y_val: &Targets,
    cfg: &FinetuneConfig,
    mut tick: impl FnMut(usize, f32, f32),
) -> Result<(Head, FinetuneReport)> {
    cfg.validate()?;
    let n = y_train.len();
    if n == 0 {
        return Err(Error::Other("fine-tuning: no training samples".into()));
    }
    if x_train.len() != n * BANDS || x_val.len() != y_val.len() * BANDS {
        return Err(Error::Other(format!(
            "fine-tuning: spectra and targets disagree ({} values for {n} samples)",
            x_train.len()
        )));
    }
    let k = y_train.outputs();
    let mut head = init_head(k, cfg.seed);
    let (loss0, metric0) = evaluate(&head, x_val, y_val);
    let (mut best, mut best_loss, mut best_epoch) = (head.clone(), loss0, 0usize);
    let mut adam = Adam {
        m: params_mut(&mut head.clone())
            .iter()
            .map(|p| vec![0.0; p.len()])
            .collect(),
        v: params_mut(&mut head.clone())
            .iter()
            .map(|p| vec![0.0; p.len()])
            .collect(),
        t: 0,
    };
    let mut order: Vec<usize> = (0..n).collect();
    let (mut h1, mut h2, mut o) = (Vec::new(), Vec::new(), Vec::new());
    let mut epochs_run = 0;
    let mut since = 0;
    for epoch in 1..=cfg.epochs {
        epochs_run = epoch;
        // Fisher-Yates with the counter generator: reproducible minibatches.
        for i in (1..n).rev() {
            let j = (hash4(cfg.seed, 0x5eed, epoch as u32, i as u32) as usize) % (i + 1);
            order.swap(i, j);
        }
        for chunk in order.chunks(cfg.batch.max(1)) {
            let bsz = chunk.len();
            let mut xb = Vec::with_capacity(bsz * BANDS);
            for &i in chunk {
                xb.extend_from_slice(&x_train[i * BANDS..(i + 1) * BANDS]);
            }
            let tb = y_train.subset(chunk);
            // forward, keeping pre-activations
            linear_fwd(&head.layers[0], &xb, bsz, &mut h1);
            let a1: Vec<f32> = h1.iter().map(|&v| gelu(v)).collect();
            linear_fwd(&head.layers[1], &a1, bsz, &mut h2);
            let a2: Vec<f32> = h2.iter().map(|&v| gelu(v)).collect();
            linear_fwd(&head.layers[2], &a2, bsz, &mut o);
            // d loss / d out (mean over the batch)
            let inv = 1.0 / bsz as f32;
            let mut d3 = o.clone();
            match &tb {
                Targets::Classes { y, k } => {
                    for (b, &yb) in y.iter().enumerate() {
                        let r = &mut d3[b * k..(b + 1) * k];
                        let m = r.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                        let mut s = 0.0;
                        for v in r.iter_mut() {
                            *v = (*v - m).exp();
                            s += *v;
                        }
                        for v in r.iter_mut() {
                            *v *= inv / s;
                        }
                        r[yb] -= inv;
                    }
                }
                Targets::Values(y) => {
                    for (d, &yb) in d3.iter_mut().zip(y) {
                        *d = (*d - yb).signum() * inv;
                    }
                }
            }
            let grads = backward(&head, &xb, &a1, &h1, &a2, &h2, &d3, bsz);
            adam.t += 1;
            let (b1, b2, eps) = (0.9f32, 0.999f32, 1e-8f32);
            let c1 = 1.0 - b1.powi(adam.t);
            let c2 = 1.0 - b2.powi(adam.t);
            for (pi, (p, g)) in params_mut(&mut head).into_iter().zip(&grads).enumerate() {
                let (m, v) = (&mut adam.m[pi], &mut adam.v[pi]);
                for j in 0..p.len() {
                    m[j] = b1 * m[j] + (1.0 - b1) * g[j];
                    v[j] = b2 * v[j] + (1.0 - b2) * g[j] * g[j];
                    p[j] -= cfg.lr * (m[j] / c1) / ((v[j] / c2).sqrt() + eps);
                }
            }
        }
        let (vl, vm) = evaluate(&head, x_val, y_val);
        tick(epoch, vl, vm);
        if y_val.len() > 0 && !vl.is_finite() {
            return Err(diverged(
                format!("the validation loss is {vl} after epoch {epoch}"),
                cfg,
            ));
        }
        if vl < best_loss || (vl.is_finite() && !best_loss.is_finite()) {
            best_loss = vl;
            best = head.clone();
            best_epoch = epoch;
            since = 0;
        } else {
            since += 1;
            if since >= cfg.patience {
                break;
            }
        }
    }
    if y_val.len() == 0 {
        best = head;
        best_epoch = epochs_run;
    }
    // Never hand back a head that computes NaN (the weights would be marked trained).
    if params_mut(&mut best)
        .iter()
        .any(|p| p.iter().any(|v| !v.is_finite()))
    {
        return Err(diverged("the head's parameters are not finite".into(), cfg));
    }
    let (vl, vm) = evaluate(&best, x_val, y_val);
    Ok((
        best,
        FinetuneReport {
            train_n: n,
            val_n: y_val.len(),
            epochs_run,
            best_epoch,
            metric: match y_train {
                Targets::Classes { .. } => "accuracy",
                Targets::Values(_) => "mae",
            },
            val_metric_before: metric0,
            val_metric_after: vm,
            val_loss_before: loss0,
            val_loss_after: vl,
        },
    ))
}

fn diverged(what: String, cfg: &FinetuneConfig) -> Error {
    Error::Other(format!(
        "fine-tuning diverged: {what}; no weights written (try a lower learning rate than {})",
        cfg.lr
    ))
}

/// Gradients of the six parameter tensors (same order as [`params_mut`]).
#[allow(clippy::too_many_arguments)]
fn backward(
    h: &Head,
    x: &[f32],
    a1: &[f32],
    h1: &[f32],
    a2: &[f32],
    h2: &[f32],
    d3: &[f32],
    n: usize,
) -> Vec<Vec<f32>> {
    let [l1, l2, l3] = &h.layers;
    let mut g: Vec<Vec<f32>> = [l1, l2, l3]
        .iter()
        .flat_map(|l| [vec![0.0; l.weight.len()], vec![0.0; l.out]])
        .collect();
    // layer 3
    let mut d2 = vec![0.0f32; n * l3.inp];
    for b in 0..n {
        let db = &d3[b * l3.out..(b + 1) * l3.out];
        let ab = &a2[b * l3.inp..(b + 1) * l3.inp];
        let dx = &mut d2[b * l3.inp..(b + 1) * l3.inp];
        for (o, &d) in db.iter().enumerate() {
            g[5][o] += d;
            axpy(&mut g[4][o * l3.inp..(o + 1) * l3.inp], d, ab);
            axpy(dx, d, &l3.weight[o * l3.inp..(o + 1) * l3.inp]);
        }
    }
    for (d, &z) in d2.iter_mut().zip(h2) {
        *d *= gelu_grad(z);
    }
    // layer 2
    let mut d1 = vec![0.0f32; n * l2.inp];
    for b in 0..n {
        let db = &d2[b * l2.out..(b + 1) * l2.out];
        let ab = &a1[b * l2.inp..(b + 1) * l2.inp];
        let dx = &mut d1[b * l2.inp..(b + 1) * l2.inp];
        for (o, &d) in db.iter().enumerate() {
            g[3][o] += d;
            axpy(&mut g[2][o * l2.inp..(o + 1) * l2.inp], d, ab);
            axpy(dx, d, &l2.weight[o * l2.inp..(o + 1) * l2.inp]);
        }
    }
    for (d, &z) in d1.iter_mut().zip(h1) {
        *d *= gelu_grad(z);
    }
    // layer 1 (no input gradient needed)
    let (gw, gb) = g.split_at_mut(1);
    for b in 0..n {
        let db = &d1[b * l1.out..(b + 1) * l1.out];
        let xb = &x[b * l1.inp..(b + 1) * l1.inp];
        for (o, &d) in db.iter().enumerate() {
            gb[0][o] += d;
            axpy(&mut gw[0][o * l1.inp..(o + 1) * l1.inp], d, xb);
        }
    }
    g
}

/// A seeded 70/30 split of `0..n` (validation first `round(frac·n)` of a seeded permutation).
pub fn random_split(n: usize, frac: f32, seed: u32) -> (Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = (hash4(seed, 0x5117, i as u32, 0) as usize) % (i + 1);
        order.swap(i, j);
    }
    let nv = ((frac * n as f32).round() as usize).min(n.saturating_sub(1));
    let mut val = order[..nv].to_vec();
    let mut train = order[nv..].to_vec();
    val.sort_unstable();
    train.sort_unstable();
    (train, val)
}
