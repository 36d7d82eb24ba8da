//! Out-of-distribution score: how far a predicted spectrum lies from the training classes.
//!
//! `python/train.py` projects the training split's predicted spectra onto their first k
//! principal components and stores, in the weights metadata under the key `"ood"` (a JSON
//! string), the mean spectrum, the k components, each training class's mean in the
//! projection and the inverse of the pooled within-class covariance. The score of a spectrum
//! s is the smallest Mahalanobis distance `min_c √((z - μ_c)ᵀ Σ⁻¹ (z - μ_c))`,
//! `z = P (s - mean)`. Training patches score about √k on average; `train_p95` and
//! `train_p99` are the 95th/99th percentiles of the training split's scores.

use crate::error::{Error, Result};
use crate::model::config::BANDS;
use crate::weights::WeightsMeta;

/// The metadata key the statistics are stored under.
pub const META_KEY: &str = "ood";

/// OOD statistics as stored with the weights.
#[derive(Clone, Debug, serde::Deserialize, serde::Serialize)]
pub struct OodStats {
    /// Projection dimension.
    pub k: usize,
    /// Training classes the means belong to.
    #[serde(default)]
    pub labels: Vec<String>,
    /// Mean predicted training spectrum (1550).
    pub mean: Vec<f64>,
    /// Principal components, k × 1550.
    pub components: Vec<Vec<f64>>,
    /// Per-class means in the projection, C × k.
    pub class_means: Vec<Vec<f64>>,
    /// Inverse pooled within-class covariance, k × k.
    pub cov_inv: Vec<Vec<f64>>,
    /// 95th percentile of the training split's scores.
    #[serde(default)]
    pub train_p95: f64,
    /// 99th percentile of the training split's scores.
    #[serde(default)]
    pub train_p99: f64,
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
        let st: OodStats = serde_json::from_str(s).map_err(|e| bad(e.to_string()))?;
        if st.k == 0 || st.components.len() != st.k {
            return Err(bad(format!(
                "k = {} but {} components",
                st.k,
                st.components.len()
            )));
        }
        if st.mean.len() != BANDS || st.components.iter().any(|c| c.len() != BANDS) {
            return Err(bad(format!("mean and components must have {BANDS} values")));
        }
        if st.class_means.is_empty() || st.class_means.iter().any(|c| c.len() != st.k) {
            return Err(bad("class_means must be C × k with C ≥ 1".into()));
        }
        if st.cov_inv.len() != st.k || st.cov_inv.iter().any(|c| c.len() != st.k) {
            return Err(bad("cov_inv must be k × k".into()));
        }
        Ok(st)
    }

    /// The score of one spectrum (1550 values; other lengths are an error).
    pub fn score(&self, spectrum: &[f32]) -> Result<f32> {
        if spectrum.len() != BANDS {
            return Err(Error::Input(format!(
                "OOD score: spectrum has {} values, expected {BANDS}",
                spectrum.len()
            )));
        }
        let z: Vec<f64> = self
            .components
            .iter()
            .map(|c| {
                c.iter()
                    .zip(spectrum.iter().zip(&self.mean))
                    .map(|(p, (s, m))| p * (*s as f64 - m))
                    .sum()
            })
            .collect();
        let mut best = f64::INFINITY;
        for mu in &self.class_means {
            let d: Vec<f64> = z.iter().zip(mu).map(|(a, b)| a - b).collect();
            let q: f64 = (0..self.k)
                .map(|i| d[i] * (0..self.k).map(|j| self.cov_inv[i][j] * d[j]).sum::<f64>())
                .sum();
            best = best.min(q.max(0.0));
        }
        Ok(best.sqrt() as f32)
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
