//! One network result as `rsnet infer` reports it: the JSON line (the same f32 digits for
//! image files, bag frames and Python) and the one-line summary for a person.

use crate::engine::BatchOutputs;
use crate::error::{Error, Result};
use crate::ood::OodStats;
use std::path::Path;

/// The JSON of result `i` of a batch (every field but what names the input), with the same
/// f32 numbers as `rsnet infer`'s lines: one [`Record`] serialises both.
pub fn result_json(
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

/// One image's result: the JSON line's fields, in the order they are printed (the spectrum
/// last, so the start of a line stays readable).
#[derive(serde::Serialize)]
pub struct Record<'a> {
    /// The image, as the user named it.
    pub image: String,
    /// Where the network ran.
    pub backend: &'static str,
    /// Whether the weights are trained.
    pub trained: bool,
    /// Class and probabilities, with a terrain head.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub terrain: Option<Terrain<'a>>,
    /// μ, with a friction head.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction: Option<f32>,
    /// The conservative bound μ_lo (`crate::friction_bound`), when the weights carry one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction_lo: Option<f32>,
    /// The OOD verdict, with OOD statistics in the weights.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ood: Option<Ood>,
    /// The predicted spectrum.
    pub spectrum: &'a [f32],
}

/// The terrain head's verdict.
#[derive(serde::Serialize)]
pub struct Terrain<'a> {
    /// The predicted class.
    pub label: &'a str,
    /// Class name → probability, in the head's class order.
    #[serde(serialize_with = "serialize_probabilities")]
    pub probabilities: (&'a [String], &'a [f32]),
}

fn serialize_probabilities<S: serde::Serializer>(
    p: &(&[String], &[f32]),
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    s.collect_map(p.0.iter().zip(p.1))
}

/// The OOD verdict.
#[derive(serde::Serialize)]
pub struct Ood {
    /// The score (Mahalanobis distance of the features).
    pub score: f32,
    /// The training set's 99th percentile of the score.
    pub train_p99: f64,
    /// Whether the score is above it.
    pub outlier: bool,
}

impl<'a> Record<'a> {
    /// Result `i` of `out` for the image at `path`.
    pub fn new(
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
    pub fn top_class(&self) -> Option<(&str, f32)> {
        let t = self.terrain.as_ref()?;
        let k = t.probabilities.0.iter().position(|l| l == t.label)?;
        Some((t.label, t.probabilities.1[k]))
    }

    /// The JSON line (f32 values printed as f32: `0.05`, not `0.05000000074505806`).
    pub fn json(&self) -> String {
        serde_json::to_string(self).expect("plain data")
    }

    /// One line for a person: file, class and its probability, μ, OOD verdict, the
    /// spectrum's range, its visible and near-infrared means and its shape.
    pub fn summary(&self) -> String {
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
