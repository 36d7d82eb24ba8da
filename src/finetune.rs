//! Task-head fine-tuning without PyTorch (paper §III-A: the task head is retrained per task
//! on the spectra of the frozen network).
//!
//! [`finetune`] is the whole workflow on a dataset ([`crate::dataset`]): choose the rows and
//! classes ([`select_rows`]), predict their spectra with the frozen network, train the head
//! ([`train_head`]: a `1550 → 512 → 128 → K` GELU head, Adam, early stopping) and return
//! weights with that head replaced (and, for a terrain head, the OOD statistics refitted for
//! its classes). `rsnet finetune` parses, calls and prints.

/// Datasets moved to [`crate::dataset`]; re-exported here for callers of the earlier paths.
pub use crate::dataset::{predict, Dataset, Predictions, Sample};
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::model::config::{BANDS, XF_STATS};
use crate::model::params::{Head, Linear};
use crate::rng::{fnv1a32, hash4, unit_f32};
use crate::weights::Weights;

/// Which head is trained.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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

/// The rows and classes a head is trained on.
#[derive(Clone, Debug)]
pub struct RowSelection {
    /// Class names in head order (terrain), or the classes whose rows are used (friction).
    pub labels: Vec<String>,
    /// Training rows.
    pub train: Vec<usize>,
    /// Validation rows (early stopping).
    pub val: Vec<usize>,
    /// Where the split came from, in words.
    pub split_note: String,
}

/// Rows for a `task` head: those of `labels` (given: rows of any split whose class is
/// listed; default: every class of the train and val rows, sorted), with a μ for friction;
/// the dataset's train/val split, or a seeded split at `val_frac` when the rows lack one.
pub fn select_rows(
    ds: &Dataset,
    task: Task,
    labels: Option<&[String]>,
    val_frac: f32,
    seed: u32,
) -> Result<RowSelection> {
    let in_tv = |i: &usize| matches!(ds.samples[*i].split.as_str(), "train" | "val");
    let given = labels.is_some();
    let labels: Vec<String> = match labels {
        Some(l) => {
            if l.iter().any(|s| s.trim().is_empty()) {
                return Err(Error::Input("fine-tuning labels: a label is empty".into()));
            }
            for c in l {
                if !ds.samples.iter().any(|s| &s.class == c) {
                    return Err(Error::Input(format!(
                        "fine-tuning labels: class {c:?} has no rows in {}",
                        ds.dir.display()
                    )));
                }
            }
            l.to_vec()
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
        .filter(|i| labels.contains(&ds.samples[*i].class) && (given || in_tv(i)))
        .filter(|i| task == Task::Terrain || ds.samples[*i].mu.is_some())
        .collect();
    if rows.len() < 2 {
        return Err(Error::Input(format!(
            "dataset {}: {} usable rows for the {} head (need at least 2)",
            ds.dir.display(),
            rows.len(),
            task.name()
        )));
    }
    if task == Task::Terrain && labels.len() < 2 {
        return Err(Error::Input(
            "a terrain head needs at least 2 classes".into(),
        ));
    }
    let of_split = |s: &str| -> Vec<usize> {
        rows.iter()
            .copied()
            .filter(|&i| ds.samples[i].split == s)
            .collect()
    };
    let (train, val) = (of_split("train"), of_split("val"));
    Ok(if train.is_empty() || val.is_empty() {
        let (t, v) = random_split(rows.len(), val_frac, seed);
        RowSelection {
            labels,
            train: t.iter().map(|&j| rows[j]).collect(),
            val: v.iter().map(|&j| rows[j]).collect(),
            split_note: format!(
                "seeded {:.0}/{:.0} split of the selected rows",
                100.0 * (1.0 - val_frac),
                100.0 * val_frac
            ),
        }
    } else {
        RowSelection {
            labels,
            train,
            val,
            split_note: "the dataset's train/val split".to_string(),
        }
    })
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

/// What [`finetune`] does.
#[derive(Clone, Debug)]
pub struct FinetuneRequest {
    /// Which head.
    pub task: Task,
    /// Patches per engine batch while predicting the spectra.
    pub batch: usize,
    /// Training settings.
    pub config: FinetuneConfig,
}

/// What [`finetune`] returns.
#[derive(Clone, Debug)]
pub struct FinetuneOutcome {
    /// The engine's weights with the head replaced (metadata: labels, source,
    /// `finetune_<task>` = the report, refitted OOD statistics for a terrain head).
    pub weights: Weights,
    /// What training did.
    pub report: FinetuneReport,
    /// Things the caller may want to show (OOD statistics refitted or dropped).
    pub notes: Vec<String>,
}

/// Fine-tunes one head of the engine's weights on rows `sel` of dataset `ds` (from
/// [`select_rows`]): predicts their spectra with the frozen network (`spectra_progress` is
/// told how many patches each batch finished), trains the head (`epoch_progress(epoch,
/// val_loss, val_metric)` once per epoch) and returns the new weights.
pub fn finetune(
    engine: &mut Engine,
    ds: &Dataset,
    sel: &RowSelection,
    req: &FinetuneRequest,
    spectra_progress: Option<&dyn Fn(usize)>,
    epoch_progress: impl FnMut(usize, f32, f32),
) -> Result<FinetuneOutcome> {
    let all: Vec<usize> = sel.train.iter().chain(&sel.val).copied().collect();
    let p = predict(engine, ds, &all, req.batch, spectra_progress)?;
    let nt = sel.train.len();
    let targets = |idx: &[usize]| -> Targets {
        match req.task {
            Task::Terrain => Targets::Classes {
                y: idx
                    .iter()
                    .map(|&i| {
                        sel.labels
                            .iter()
                            .position(|l| *l == ds.samples[i].class)
                            .expect("selected rows have a listed class")
                    })
                    .collect(),
                k: sel.labels.len(),
            },
            Task::Friction => Targets::Values(
                idx.iter()
                    .map(|&i| ds.samples[i].mu.expect("selected rows have mu"))
                    .collect(),
            ),
        }
    };
    let y_train = targets(&sel.train);
    let (head, report) = train_head(
        &p.spectra[..nt * BANDS],
        &y_train,
        &p.spectra[nt * BANDS..],
        &targets(&sel.val),
        &req.config,
        epoch_progress,
    )?;
    let mut w = engine.weights().clone();
    let mut notes = Vec::new();
    match req.task {
        Task::Terrain => {
            w.params.terrain = Some(head);
            w.meta.labels = Some(sel.labels.clone());
            // The OOD statistics describe the classes the head knows: refit them on the
            // training rows for the new classes (the frozen backbone's features are unchanged).
            let Targets::Classes { y, .. } = &y_train else {
                unreachable!("terrain targets are classes")
            };
            match crate::ood::OodStats::fit(
                &p.xf_stats[..nt * XF_STATS],
                y,
                sel.labels.clone(),
                0.99,
            ) {
                Ok(st) => {
                    notes.push(format!(
                        "OOD statistics refitted on the {nt} training patches (k = {}, p99 {:.2})",
                        st.k, st.train_p99
                    ));
                    w.meta.extra.insert(
                        crate::ood::META_KEY.to_string(),
                        serde_json::to_string(&st).expect("statistics serialise"),
                    );
                }
                Err(e) => {
                    notes.push(format!(
                        "warning: the new weights carry no OOD statistics ({e})"
                    ));
                    w.meta.extra.remove(crate::ood::META_KEY);
                }
            }
        }
        Task::Friction => w.params.friction = Some(head),
    }
    let task = req.task.name();
    w.meta.source = format!(
        "{}; {task} head fine-tuned by rsnet finetune on {}",
        w.meta.source,
        ds.dir.display()
    );
    w.meta.extra.insert(
        format!("finetune_{task}"),
        serde_json::to_string(&report).expect("report serialises"),
    );
    Ok(FinetuneOutcome {
        weights: w,
        report,
        notes,
    })
}
