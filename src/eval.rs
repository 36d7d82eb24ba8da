//! The paper's RS-Net figures over a dataset (Table I, Figs. 9/12): spectral MSE mean ± std,
//! the terrain confusion matrix and per-class accuracy, friction MAE, the OOD score's AUROC
//! (validation vs held-out classes), and the quality of the predicted curves — roughness
//! (mean |s[b+1] − s[b]|, against the targets') and dead bands (bands 0 for every patch).
//! [`evaluate`] computes them all; the metric functions are usable on their own.
//! `rsnet eval` prints them; `python/evaluate.py` computes the same figures in PyTorch.

use crate::backend::BackendChoice;
use crate::cpu::Precision;
use crate::dataset::{predict_rescaled, Dataset, Predictions};
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::model::config::BANDS;
use crate::ood::{auroc, OodStats};
use std::collections::BTreeMap;

/// Mean and sample standard deviation (n − 1; 0 for a single value).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

/// Mean squared error between a predicted and a target spectrum.
pub fn mse(pred: &[f32], target: &[f32]) -> f64 {
    pred.iter()
        .zip(target)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum::<f64>()
        / pred.len().max(1) as f64
}

/// Roughness of a spectrum: mean |s[b+1] − s[b]| over neighbouring bands. Measured
/// reflectance on the 0.41 nm grid is ≈ 2e-5.
pub fn roughness(s: &[f32]) -> f64 {
    if s.len() < 2 {
        return 0.0;
    }
    s.windows(2)
        .map(|w| (w[1] - w[0]).abs() as f64)
        .sum::<f64>()
        / (s.len() - 1) as f64
}

/// Bands that are ≤ 0 in every one of the `spectra` (`n × bands`, row-major): output units
/// that never open.
pub fn dead_bands(spectra: &[f32], bands: usize) -> Vec<usize> {
    let mut open = vec![false; bands];
    for row in spectra.chunks_exact(bands) {
        for (o, &v) in open.iter_mut().zip(row) {
            *o |= v > 0.0;
        }
    }
    (0..bands).filter(|&b| !open[b]).collect()
}

/// Index of the largest value (first of equals; 0 for an empty row).
pub fn argmax(row: &[f32]) -> usize {
    (0..row.len())
        .max_by(|&x, &y| row[x].total_cmp(&row[y]).then(y.cmp(&x)))
        .unwrap_or(0)
}

/// Confusion matrix `k × k` (rows true class, columns the argmax of `probs`, `n × k`).
pub fn confusion(probs: &[f32], k: usize, truth: &[usize]) -> Vec<Vec<usize>> {
    let mut cm = vec![vec![0usize; k]; k];
    for (row, &t) in probs.chunks_exact(k).zip(truth) {
        cm[t][argmax(row)] += 1;
    }
    cm
}

/// Overall accuracy of a confusion matrix (None when it is empty).
pub fn accuracy(cm: &[Vec<usize>]) -> Option<f64> {
    let n: usize = cm.iter().flatten().sum();
    let right: usize = (0..cm.len()).map(|c| cm[c][c]).sum();
    (n > 0).then(|| right as f64 / n as f64)
}

/// Per-class accuracy (recall) of each row of a confusion matrix (None for an empty row).
pub fn per_class_accuracy(cm: &[Vec<usize>]) -> Vec<Option<f64>> {
    cm.iter()
        .enumerate()
        .map(|(c, row)| {
            let n: usize = row.iter().sum();
            (n > 0).then(|| row[c] as f64 / n as f64)
        })
        .collect()
}

/// Mean absolute error over pairs (None when there are none).
pub fn mae(pairs: impl IntoIterator<Item = (f32, f32)>) -> Option<f64> {
    let (mut s, mut n) = (0.0f64, 0usize);
    for (a, b) in pairs {
        s += (a - b).abs() as f64;
        n += 1;
    }
    (n > 0).then(|| s / n as f64)
}

/// What [`evaluate`] scores.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// Splits scored (e.g. `["val"]`); rows of split `heldout` not among them are the OOD
    /// positives and the held-out figures.
    pub splits: Vec<String>,
    /// Patches per engine batch.
    pub batch: usize,
    /// Magnification of every patch before the network ([`crate::dataset::rescale_crop`];
    /// 1 = as stored).
    pub rescale: f32,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            splits: vec!["val".into()],
            batch: 16,
            rescale: 1.0,
        }
    }
}

/// Terrain figures (weights with a terrain head).
#[derive(Clone, Debug, serde::Serialize)]
pub struct TerrainFigures {
    /// Class names, in head order.
    pub labels: Vec<String>,
    /// Rows true class, columns predicted.
    pub confusion: Vec<Vec<usize>>,
    /// Overall accuracy.
    pub accuracy: f64,
    /// Accuracy of each class (null for a class without rows).
    pub per_class_accuracy: BTreeMap<String, Option<f64>>,
}

/// How a reduced-precision evaluation compares with the f32 path on the same rows (what
/// bf16 costs): `rsnet eval --precision bf16` reports it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct VsF32 {
    /// Rows compared (the scored rows).
    pub n: usize,
    /// Share of them whose terrain class equals the f32 path's (weights with a terrain head).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label_agreement: Option<f64>,
    /// Largest |spectrum − f32 spectrum| over the rows, × the largest |f32 spectrum| value.
    pub spectrum_max_err_rel: f64,
}

/// The figures of one evaluation (JSON field names as `python/evaluate.py`'s).
#[derive(Clone, Debug, serde::Serialize)]
pub struct EvalReport {
    /// Scored rows.
    pub n: usize,
    /// Magnification applied to every patch.
    pub rescale: f32,
    /// Spectral MSE per patch: mean over the scored rows.
    pub mse_mean: f64,
    /// … and its sample standard deviation.
    pub mse_std: f64,
    /// Mean roughness of the predicted spectra ([`roughness`]).
    pub roughness_mean: f64,
    /// Mean roughness of the target spectra.
    pub target_roughness_mean: f64,
    /// Bands 0 for every scored patch ([`dead_bands`]).
    pub dead_bands: Vec<usize>,
    /// Terrain figures.
    #[serde(flatten)]
    pub terrain: Option<TerrainFigures>,
    /// Friction MAE over the scored rows with a μ.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction_mae: Option<f64>,
    /// Friction MAE over the held-out rows with a μ.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction_mae_heldout: Option<f64>,
    /// Spectral MSE mean over the held-out rows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heldout_mse_mean: Option<f64>,
    /// AUROC of the OOD score, scored rows vs held-out rows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ood_auroc: Option<f64>,
    /// … per held-out class.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ood_auroc_per_class: Option<BTreeMap<String, f64>>,
    /// The precision the network computed in ("f32" or "bf16").
    pub precision: String,
    /// Below f32: the same scored rows on the f32 CPU path, compared.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vs_f32: Option<VsF32>,
}

/// `p`'s first `n` rows against `r`'s (the f32 path's), as [`VsF32`].
pub fn compare_to_f32(p: &Predictions, r: &Predictions, n: usize) -> VsF32 {
    let (sp, sr) = (&p.spectra[..n * BANDS], &r.spectra[..n * BANDS]);
    let ref_max = sr.iter().fold(0f32, |m, v| m.max(v.abs()));
    let err = sp
        .iter()
        .zip(sr)
        .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    let label_agreement = match (&p.probs, &r.probs) {
        (Some(a), Some(b)) if n > 0 => {
            let k = p.k;
            let same = (0..n)
                .filter(|&j| argmax(&a[j * k..(j + 1) * k]) == argmax(&b[j * k..(j + 1) * k]))
                .count();
            Some(same as f64 / n as f64)
        }
        _ => None,
    };
    VsF32 {
        n,
        label_agreement,
        spectrum_max_err_rel: (err / ref_max.max(f32::MIN_POSITIVE)) as f64,
    }
}

/// Scores the engine's weights on dataset `ds`; `progress` is told how many patches each
/// batch finished.
pub fn evaluate(
    engine: &mut Engine,
    ds: &Dataset,
    opts: &EvalOptions,
    progress: Option<&dyn Fn(usize)>,
) -> Result<EvalReport> {
    let ds_err = |m: String| Error::Other(format!("dataset {}: {m}", ds.dir.display()));
    let splits: Vec<&str> = opts.splits.iter().map(String::as_str).collect();
    let va = ds.indices(&splits);
    if va.is_empty() {
        return Err(ds_err(format!(
            "no rows in split {}",
            opts.splits.join(",")
        )));
    }
    let ho: Vec<usize> = ds
        .indices(&["heldout"])
        .into_iter()
        .filter(|i| !va.contains(i))
        .collect();
    let labels = engine.weights().meta.labels.clone();
    let ood = OodStats::from_meta(&engine.weights().meta)?;
    // Every scored row's class must be a class of the terrain head.
    let truth: Option<Vec<usize>> = match &labels {
        Some(l) => Some(
            va.iter()
                .map(|&i| {
                    let c = &ds.samples[i].class;
                    l.iter().position(|x| x == c).ok_or_else(|| {
                        ds_err(format!(
                            "row {} has class {c:?}, which is not one of the weights' classes ({}); \
                             mark it split heldout or evaluate weights that know it",
                            i + 2,
                            l.join(",")
                        ))
                    })
                })
                .collect::<Result<Vec<_>>>()?,
        ),
        None => None,
    };
    let all: Vec<usize> = va.iter().chain(&ho).copied().collect();
    let p = predict_rescaled(engine, ds, &all, opts.batch, opts.rescale, progress)?;
    let nv = va.len();
    let errs: Vec<f64> = (0..all.len())
        .map(|j| mse(p.spectrum(j), ds.spectrum(all[j])))
        .collect();
    let (mse_mean, mse_std) = mean_std(&errs[..nv]);
    let rough: Vec<f64> = (0..nv).map(|j| roughness(p.spectrum(j))).collect();
    let t_rough: Vec<f64> = va.iter().map(|&i| roughness(ds.spectrum(i))).collect();
    let terrain = match (&p.probs, &truth, &labels) {
        (Some(probs), Some(t), Some(l)) => {
            let cm = confusion(&probs[..nv * p.k], p.k, t);
            let per = per_class_accuracy(&cm);
            Some(TerrainFigures {
                labels: l.clone(),
                accuracy: accuracy(&cm).unwrap_or(0.0),
                per_class_accuracy: l.iter().cloned().zip(per).collect(),
                confusion: cm,
            })
        }
        _ => None,
    };
    let mu_err = |range: std::ops::Range<usize>| {
        p.friction
            .as_ref()
            .and_then(|f| mae(range.filter_map(|j| ds.samples[all[j]].mu.map(|mu| (f[j], mu)))))
    };
    let mut r = EvalReport {
        n: nv,
        rescale: opts.rescale,
        mse_mean,
        mse_std,
        roughness_mean: mean_std(&rough).0,
        target_roughness_mean: mean_std(&t_rough).0,
        dead_bands: dead_bands(&p.spectra[..nv * BANDS], BANDS),
        terrain,
        friction_mae: mu_err(0..nv),
        friction_mae_heldout: mu_err(nv..all.len()),
        heldout_mse_mean: None,
        ood_auroc: None,
        ood_auroc_per_class: None,
        precision: engine.precision().name().into(),
        vs_f32: None,
    };
    if engine.precision() != Precision::F32 {
        // The same scored rows through the f32 CPU path: what the reduced precision costs.
        let mut f32_engine = Engine::new(engine.weights().clone(), BackendChoice::Cpu)?;
        let scored = &all[..nv];
        let r32 = predict_rescaled(&mut f32_engine, ds, scored, opts.batch, opts.rescale, None)?;
        r.vs_f32 = Some(compare_to_f32(&p, &r32, nv));
    }
    if !ho.is_empty() {
        r.heldout_mse_mean = Some(mean_std(&errs[nv..]).0);
        if let Some(st) = &ood {
            let sc = (0..all.len())
                .map(|j| st.score(p.xf_stats(j)))
                .collect::<Result<Vec<f32>>>()?;
            r.ood_auroc = Some(auroc(&sc[..nv], &sc[nv..]));
            let mut per = BTreeMap::new();
            for &i in &ho {
                let c = &ds.samples[i].class;
                if per.contains_key(c) {
                    continue;
                }
                let pos: Vec<f32> = (nv..all.len())
                    .filter(|&j| &ds.samples[all[j]].class == c)
                    .map(|j| sc[j])
                    .collect();
                per.insert(c.clone(), auroc(&sc[..nv], &pos));
            }
            r.ood_auroc_per_class = Some(per);
        }
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_on_known_values() {
        assert_eq!(mse(&[1.0, 2.0], &[1.0, 4.0]), 2.0);
        assert_eq!(roughness(&[0.0, 1.0, 0.0, 0.5]), (1.0 + 1.0 + 0.5) / 3.0);
        assert_eq!(dead_bands(&[0.5, 1.0, 0.0, 0.0, 2.0, -1.0], 3), vec![2]);
        let cm = confusion(&[0.9, 0.1, 0.2, 0.8, 0.6, 0.4], 2, &[0, 1, 1]);
        assert_eq!(cm, vec![vec![1, 0], vec![1, 1]]);
        assert_eq!(accuracy(&cm), Some(2.0 / 3.0));
        assert_eq!(per_class_accuracy(&cm), vec![Some(1.0), Some(0.5)]);
        assert_eq!(mae([(1.0, 0.5), (0.0, 0.5)]), Some(0.5));
        assert_eq!(mae(std::iter::empty()), None);
        let (m, s) = mean_std(&[1.0, 3.0]);
        assert_eq!((m, s), (2.0, 2f64.sqrt()));
        assert_eq!(argmax(&[0.5, 0.5, 0.1]), 0);
    }

    #[test]
    fn compare_to_f32_counts_labels_and_scales_the_error() {
        let pred = |spec: [f32; 2], probs: [f32; 4]| Predictions {
            spectra: [spec[0]; BANDS]
                .into_iter()
                .chain([spec[1]; BANDS])
                .collect(),
            probs: Some(probs.to_vec()),
            k: 2,
            friction: None,
            xf_stats: vec![],
        };
        // Row 0: same class, spectrum off by 0.1; row 1: classes differ.
        let r = pred([2.0, -4.0], [0.9, 0.1, 0.2, 0.8]);
        let p = pred([2.1, -4.0], [0.6, 0.4, 0.7, 0.3]);
        let c = compare_to_f32(&p, &r, 2);
        assert_eq!(c.n, 2);
        assert_eq!(c.label_agreement, Some(0.5));
        assert!(
            (c.spectrum_max_err_rel - 0.1 / 4.0).abs() < 1e-6,
            "{}",
            c.spectrum_max_err_rel
        );
        // Only the first row compared: it agrees.
        assert_eq!(compare_to_f32(&p, &r, 1).label_agreement, Some(1.0));
    }
}
