//! The conservative friction bound μ_lo reported beside the network's μ̂.
//!
//! μ̂ is the friction head's estimate, calibrated to be right on average; a controller that
//! must not ask a foot for more tangential force than the ground gives wants a bound that the
//! true μ rarely falls below. `python/train.py` computes one by split conformal prediction: it
//! holds a tenth of the training split's source spectra out of training, runs random views of
//! those patches through the trained network and takes, per predicted class k, the margin
//! m_k such that μ ≥ μ̂ − m_k on a fraction `coverage` (0.9) of them. The margins are stored
//! in the weights metadata under `"friction_lower"`; μ_lo = max(0, μ̂ − m_k). The model card
//! (`weights/README.md`) gives the coverage measured on the validation split.

use crate::error::{Error, Result};
use crate::weights::WeightsMeta;

/// The metadata key the margins are stored under.
pub const META_KEY: &str = "friction_lower";
/// The format this build reads.
pub const FORMAT: &str = "conformal-margin-v1";

/// Conformal margins as stored with the weights.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct FrictionBound {
    /// [`FORMAT`].
    pub format: String,
    /// The fraction of calibration patches whose μ is at least μ_lo.
    pub coverage: f64,
    /// The margin over every calibration view (used without a terrain class).
    pub margin: f64,
    /// The margin per predicted terrain class (empty: the global one for every class).
    #[serde(default)]
    pub class_margins: Vec<f64>,
    /// What the margins were calibrated on, in words.
    #[serde(default)]
    pub calibration: String,
}

impl FrictionBound {
    /// The bound stored in `meta`, `Ok(None)` when there is none; a malformed one is an error
    /// naming what is wrong.
    pub fn from_meta(meta: &WeightsMeta) -> Result<Option<FrictionBound>> {
        match meta.extra.get(META_KEY) {
            None => Ok(None),
            Some(s) => FrictionBound::parse(s).map(Some),
        }
    }

    /// Parses and checks the JSON form.
    pub fn parse(s: &str) -> Result<FrictionBound> {
        let bad = |m: String| {
            Error::Other(format!(
                "friction bound (weights metadata \"{META_KEY}\"): {m}"
            ))
        };
        let b: FrictionBound = serde_json::from_str(s).map_err(|e| bad(e.to_string()))?;
        if b.format != FORMAT {
            return Err(bad(format!(
                "format \"{}\", this build reads \"{FORMAT}\"",
                b.format
            )));
        }
        let ok = |m: f64| m.is_finite() && (0.0..=10.0).contains(&m);
        if !ok(b.margin) || !b.class_margins.iter().copied().all(ok) {
            return Err(bad("margins must be finite and in 0..=10".into()));
        }
        if !(b.coverage > 0.0 && b.coverage < 1.0) {
            return Err(bad(format!("coverage {} is not in (0, 1)", b.coverage)));
        }
        Ok(b)
    }

    /// The margin for a patch whose most probable class is `class` (the global one without
    /// a class, or for a class the file has no margin for).
    pub fn margin(&self, class: Option<usize>) -> f64 {
        class
            .and_then(|k| self.class_margins.get(k).copied())
            .unwrap_or(self.margin)
    }

    /// μ_lo for an estimate `mu` whose patch's most probable class is `class`: μ̂ − m, never
    /// below 0 (a non-finite μ̂ stays as it is, for the caller's checks to see).
    pub fn lower(&self, mu: f32, class: Option<usize>) -> f32 {
        if !mu.is_finite() {
            return mu;
        }
        (f64::from(mu) - self.margin(class)).max(0.0) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bound() -> FrictionBound {
        FrictionBound::parse(
            r#"{"format":"conformal-margin-v1","coverage":0.9,"margin":0.1,"class_margins":[0.02,0.3]}"#,
        )
        .unwrap()
    }

    #[test]
    fn lower_subtracts_the_predicted_class_margin_and_clamps_at_zero() {
        let b = bound();
        assert!((b.lower(0.74, Some(0)) - 0.72).abs() < 1e-6);
        assert!((b.lower(0.74, Some(1)) - 0.44).abs() < 1e-6);
        // no class, or a class without a margin: the global one
        assert!((b.lower(0.74, None) - 0.64).abs() < 1e-6);
        assert!((b.lower(0.74, Some(7)) - 0.64).abs() < 1e-6);
        assert_eq!(b.lower(0.2, Some(1)), 0.0);
        assert!(b.lower(f32::NAN, Some(0)).is_nan());
    }

    #[test]
    fn malformed_bounds_are_errors_that_name_the_key() {
        for s in [
            "not json",
            r#"{"format":"other","coverage":0.9,"margin":0.1}"#,
            r#"{"format":"conformal-margin-v1","coverage":0.9,"margin":-0.1}"#,
            r#"{"format":"conformal-margin-v1","coverage":1.5,"margin":0.1}"#,
            r#"{"format":"conformal-margin-v1","coverage":0.9,"margin":0.1,"class_margins":[1e9]}"#,
        ] {
            let e = FrictionBound::parse(s).unwrap_err().to_string();
            assert!(e.contains("friction_lower"), "{e}");
        }
    }
}
