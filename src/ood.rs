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
