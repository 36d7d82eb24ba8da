//! Out-of-distribution score: how far a patch lies from the training classes.
//!
//! The score works on the texture statistics of the backbone's fused features x_f (each of
//! its 160 channels' mean and standard deviation over the 28 × 28 pixels,
//! [`BatchOutputs::xf_stats`](crate::engine::BatchOutputs::xf_stats)), which every pass returns
//! beside the spectrum. It is the *relative* Mahalanobis distance of Ren et al. 2021
//! (arXiv 2106.09022): with z the standardised statistics projected on the first k principal
//! components of the training split,
//! `score = min_c (z − μ_c)ᵀ Σ⁻¹ (z − μ_c) − (z − μ₀)ᵀ Σ₀⁻¹ (z − μ₀)`,
//! Σ the pooled within-class covariance, μ₀/Σ₀ the training split as one class. The second
//! term removes what every patch shares (lighting, exposure), which the plain distance
//! mistakes for novelty.
//!
//! Why not the predicted spectrum: the spectral head is trained to map every input onto a
//! training class's spectrum, so an unseen material comes out looking like a seen one — on
//! the bundled model a spectrum-projection score separates the held-out classes at AUROC
//! ≈ 0.54, these statistics at ≈ 0.8 (`weights/README.md`).
//!
//! `python/train.py` fits the statistics on the training split and stores them in the
//! weights metadata under `"ood"` (a JSON string, [`OodStats`]); `train_p95`/`train_p99`
//! are percentiles of the training split's scores (above p99: an outlier).

use crate::error::{Error, Result};
use crate::model::config::XF_STATS;
use crate::weights::WeightsMeta;

/// The metadata key the statistics are stored under.
pub const META_KEY: &str = "ood";
/// The statistics format this build reads.
pub const FORMAT: &str = "xf-stats-relative-mahalanobis-v2";

/// OOD statistics as stored with the weights.
#[derive(Clone, Debug, serde::Deserialize, serde::Serialize)]
pub struct OodStats {
    /// [`FORMAT`].
    pub format: String,
    /// Projection dimension.
    pub k: usize,
    /// Training classes the means belong to.
    #[serde(default)]
    pub labels: Vec<String>,
    /// Mean of the training split's x_f statistics (`XF_STATS`).
    pub mean: Vec<f64>,
    /// Their standard deviations (the standardisation before projecting).
    pub scale: Vec<f64>,
    /// Principal components, k × `XF_STATS`.
    pub components: Vec<Vec<f64>>,
    /// Per-class means in the projection, C × k.
    pub class_means: Vec<Vec<f64>>,
    /// Inverse pooled within-class covariance, k × k.
    pub cov_inv: Vec<Vec<f64>>,
    /// Mean of the training split in the projection (k).
    pub background_mean: Vec<f64>,
    /// Inverse covariance of the training split in the projection, k × k.
    pub background_cov_inv: Vec<Vec<f64>>,
    /// 95th percentile of the training split's scores.
    pub train_p95: f64,
    /// 99th percentile of the training split's scores.
    pub train_p99: f64,
}

fn quad(m: &[Vec<f64>], d: &[f64]) -> f64 {
    m.iter()
        .zip(d)
        .map(|(row, di)| di * row.iter().zip(d).map(|(a, b)| a * b).sum::<f64>())
        .sum()
}

impl OodStats {
    /// The statistics stored in `meta`, `Ok(None)` when there are none; malformed ones are
    /// an error naming what is wrong.
    pub fn from_meta(meta: &WeightsMeta) -> Result<Option<OodStats>> {
        match meta.extra.get(META_KEY) {
            None => Ok(None),
            Some(s) => OodStats::parse(s).map(Some),
        }
    }

    /// Parses and checks the JSON form.
    pub fn parse(s: &str) -> Result<OodStats> {
        let bad =
            |m: String| Error::Other(format!("OOD statistics (weights metadata \"ood\"): {m}"));
        let v: serde_json::Value = serde_json::from_str(s).map_err(|e| bad(e.to_string()))?;
        match v.get("format").and_then(|f| f.as_str()) {
            Some(FORMAT) => {}
            Some(f) => {
                return Err(bad(format!(
                    "format \"{f}\", this build reads \"{FORMAT}\""
                )))
            }
            None => {
                return Err(bad(format!(
                    "no \"format\" (statistics of the predicted spectra from before 2026-12; \
                     this build reads \"{FORMAT}\": re-run python/train.py)"
                )))
            }
        }
        let st: OodStats = serde_json::from_value(v).map_err(|e| bad(e.to_string()))?;
        let k = st.k;
        let square = |m: &[Vec<f64>]| m.len() == k && m.iter().all(|r| r.len() == k);
        if k == 0 || st.components.len() != k {
            return Err(bad(format!(
                "k = {k} but {} components",
                st.components.len()
            )));
        }
        if st.mean.len() != XF_STATS
            || st.scale.len() != XF_STATS
            || st.components.iter().any(|c| c.len() != XF_STATS)
        {
            return Err(bad(format!(
                "mean, scale and components must have {XF_STATS} values"
            )));
        }
        if st.scale.iter().any(|s| s.is_nan() || *s <= 0.0) {
            return Err(bad("scale must be > 0".into()));
        }
        if st.class_means.is_empty() || st.class_means.iter().any(|c| c.len() != k) {
            return Err(bad("class_means must be C × k with C ≥ 1".into()));
        }
        if !square(&st.cov_inv) || !square(&st.background_cov_inv) || st.background_mean.len() != k
        {
            return Err(bad(
                "cov_inv and background_cov_inv must be k × k, background_mean k".into(),
            ));
        }
        Ok(st)
    }

    /// The score of one patch from its x_f statistics (`XF_STATS` values; other lengths and
    /// non-finite values are an error).
    pub fn score(&self, xf_stats: &[f32]) -> Result<f32> {
        if xf_stats.len() != XF_STATS {
            return Err(Error::Input(format!(
                "OOD score: {} feature statistics, expected {XF_STATS}",
                xf_stats.len()
            )));
        }
        if xf_stats.iter().any(|v| !v.is_finite()) {
            return Err(Error::Input(
                "OOD score: non-finite feature statistics".into(),
            ));
        }
        let x: Vec<f64> = xf_stats
            .iter()
            .zip(self.mean.iter().zip(&self.scale))
            .map(|(v, (m, s))| (*v as f64 - m) / s)
            .collect();
        let z: Vec<f64> = self
            .components
            .iter()
            .map(|c| c.iter().zip(&x).map(|(p, v)| p * v).sum())
            .collect();
        let diff = |mu: &[f64]| -> Vec<f64> { z.iter().zip(mu).map(|(a, b)| a - b).collect() };
        let near = self
            .class_means
            .iter()
            .map(|mu| quad(&self.cov_inv, &diff(mu)))
            .fold(f64::INFINITY, f64::min);
        let background = quad(&self.background_cov_inv, &diff(&self.background_mean));
        Ok((near - background) as f32)
    }
}

/// numpy's default percentile (linear interpolation between order statistics).
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let pos = (sorted.len() - 1) as f64 * q / 100.0;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (pos - lo as f64) * (sorted[hi] - sorted[lo])
}

impl OodStats {
    /// Fits the statistics on `features` (`n × XF_STATS`, row i of class `classes[i]` <
    /// `labels.len()`), keeping the smallest k whose components explain `var_kept` of the
    /// variance, at most (n − C)/2 — `python/train.py`'s `ood_stats`, so `rsnet finetune`
    /// can refit them for new classes without Python.
    pub fn fit(
        features: &[f32],
        classes: &[usize],
        labels: Vec<String>,
        var_kept: f64,
    ) -> Result<OodStats> {
        use nalgebra::{DMatrix, DVector, SymmetricEigen};
        let (n, d, c) = (classes.len(), XF_STATS, labels.len());
        let bad = |m: String| Error::Input(format!("fitting OOD statistics: {m}"));
        if features.len() != n * d || n < 2 || c == 0 {
            return Err(bad(format!(
                "{} values for {n} rows of {d} (need ≥ 2 rows and ≥ 1 class)",
                features.len()
            )));
        }
        if features.iter().any(|v| !v.is_finite()) {
            return Err(bad("non-finite features".into()));
        }
        let mut count = vec![0usize; c];
        for &k in classes {
            *count
                .get_mut(k)
                .ok_or_else(|| bad(format!("class {k} of {c}")))? += 1;
        }
        if let Some(e) = count.iter().position(|&m| m == 0) {
            return Err(bad(format!("class \"{}\" has no rows", labels[e])));
        }
        let x = DMatrix::from_row_slice(n, d, features).map(f64::from);
        let mean: Vec<f64> = (0..d).map(|j| x.column(j).mean()).collect();
        let scale: Vec<f64> = (0..d)
            .map(|j| x.column(j).map(|v| (v - mean[j]).powi(2)).mean().sqrt() + 1e-6)
            .collect();
        let z = DMatrix::from_fn(n, d, |i, j| (x[(i, j)] - mean[j]) / scale[j]);
        // principal axes: eigenvectors of zᵀz, largest eigenvalue first
        let eig = SymmetricEigen::new(z.transpose() * &z);
        let mut order: Vec<usize> = (0..d).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let ev: Vec<f64> = order.iter().map(|&i| eig.eigenvalues[i].max(0.0)).collect();
        let total: f64 = ev.iter().sum();
        let mut acc = 0.0;
        let by_var = ev
            .iter()
            .position(|v| {
                acc += v;
                acc / total >= var_kept
            })
            .map_or(d, |i| i + 1);
        let k = by_var.min((n.saturating_sub(c)) / 2).max(1);
        let comp = DMatrix::from_fn(k, d, |r, j| eig.eigenvectors[(j, order[r])]);
        let p = &z * comp.transpose(); // n × k
        let mut cm = DMatrix::zeros(c, k);
        for i in 0..n {
            let mut row = cm.row_mut(classes[i]);
            row += p.row(i) / count[classes[i]] as f64;
        }
        let resid = DMatrix::from_fn(n, k, |i, j| p[(i, j)] - cm[(classes[i], j)]);
        let eye = DMatrix::<f64>::identity(k, k);
        let within = resid.transpose() * &resid / n as f64 + &eye * 1e-6;
        let bm: DVector<f64> = DVector::from_fn(k, |j, _| p.column(j).mean());
        let centred = DMatrix::from_fn(n, k, |i, j| p[(i, j)] - bm[j]);
        let background = centred.transpose() * &centred / (n - 1) as f64 + &eye * 1e-6;
        let inv = |m: DMatrix<f64>, what: &str| {
            m.try_inverse()
                .ok_or_else(|| bad(format!("{what} covariance is singular")))
        };
        let rows = |m: &DMatrix<f64>| -> Vec<Vec<f64>> {
            (0..m.nrows())
                .map(|i| m.row(i).iter().copied().collect())
                .collect()
        };
        let mut st = OodStats {
            format: FORMAT.into(),
            k,
            labels,
            mean,
            scale,
            components: rows(&comp),
            class_means: rows(&cm),
            cov_inv: rows(&inv(within, "within-class")?),
            background_mean: bm.iter().copied().collect(),
            background_cov_inv: rows(&inv(background, "background")?),
            train_p95: 0.0,
            train_p99: 0.0,
        };
        let mut s: Vec<f64> = features
            .chunks_exact(d)
            .map(|f| st.score(f).map(f64::from))
            .collect::<Result<_>>()?;
        s.sort_by(f64::total_cmp);
        st.train_p95 = percentile(&s, 95.0);
        st.train_p99 = percentile(&s, 99.0);
        Ok(st)
    }
}

/// Area under the ROC curve of `pos` against `neg`: P(score_pos > score_neg), ties half.
pub fn auroc(neg: &[f32], pos: &[f32]) -> f64 {
    if neg.is_empty() || pos.is_empty() {
        return f64::NAN;
    }
    let mut wins = 0.0f64;
    for p in pos {
        for n in neg {
            wins += if p > n {
                1.0
            } else if p == n {
                0.5
            } else {
                0.0
            };
        }
    }
    wins / (pos.len() * neg.len()) as f64
}
