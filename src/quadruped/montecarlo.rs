//! Paper Table III: the same episode walked by three controllers — a fixed μ (0.5), the
//! network's μ̂ from a patch of the ground, and the oracle that knows the true μ.
//!
//! Each episode samples a terrain class (uniformly over the classes on offer), an RGB patch
//! of that class from the dataset's rows, and a true μ: the class's μ times (1 + s·N(0, 1)),
//! s = `spread` (0.1 by default), clamped to the paper's range [0.05, 1.0]. μ̂ is the
//! bundled network's friction head on the patch, computed for all episodes in one batched
//! pass before any simulation ([`estimate_mu`]). Classes without patches (the built-in table,
//! [`builtin_mu`]) are walked by the fixed and oracle controllers only.

use super::episode::{run_episode, EpisodeConfig, EpisodeResult};
use super::mpc::Cone;
use super::sim::FrictionModel;
use crate::engine::Engine;
use crate::error::Result;
use crate::finetune::Dataset;
use crate::preprocess::load_image;
use crate::rng::{hash4, normal_f32, unit_f32};
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;

/// Paper range of true μ.
pub const MU_RANGE: (f64, f64) = (0.05, 1.0);

/// Class μ for terrains the dataset may lack: (class, μ, source).
pub const BUILTIN_MU: &[(&str, f64, &str)] = &[
    ("asphalt", 0.74, "Brandao et al. 2016 asphalt 0.74+-0.12"),
    ("grass", 0.53, "Brandao et al. 2016 grass 0.53+-0.10"),
    ("sand", 0.60, "assumption (data/README.md)"),
    ("soil", 0.65, "assumption (data/README.md)"),
    ("tile", 0.70, "EF-Net lookup tile 0.7"),
    ("brick", 0.70, "EF-Net lookup brick 0.7"),
    ("concrete", 0.80, "EF-Net lookup concrete 0.8"),
    ("gravel", 0.80, "EF-Net lookup stone/gravel 0.8"),
    ("mulch", 0.55, "assumption (data/README.md)"),
    ("carpet", 0.30, "EF-Net lookup carpet 0.3"),
    ("ice", 0.10, "EF-Net lookup ice 0.1"),
    (
        "slick_plate",
        0.10,
        "assumption: the dataset's slick plate (data/README.md), EF-Net's ice value",
    ),
    (
        "oiled_plate",
        0.05,
        "assumption: lubricated metal, low end of 0.05-0.1",
    ),
];

/// The built-in μ of `class`, if the table has it.
pub fn builtin_mu(class: &str) -> Option<f64> {
    BUILTIN_MU
        .iter()
        .find(|(c, _, _)| c.eq_ignore_ascii_case(class))
        .map(|&(_, m, _)| m)
}

/// A class the Monte Carlo may draw: its μ and its patches (none for a built-in class).
#[derive(Clone, Debug)]
pub struct TerrainClass {
    /// Name.
    pub name: String,
    /// The class's μ.
    pub mu: f64,
    /// Patch images of the class.
    pub patches: Vec<PathBuf>,
}

/// The classes of a dataset's rows in `splits` (μ from the rows; rows without μ are
/// skipped), in order of first appearance.
pub fn classes_from_dataset(ds: &Dataset, splits: &[&str]) -> Vec<TerrainClass> {
    let mut out: Vec<TerrainClass> = Vec::new();
    for i in ds.indices(splits) {
        let s = &ds.samples[i];
        let Some(mu) = s.mu else { continue };
        match out.iter_mut().find(|c| c.name == s.class) {
            Some(c) => c.patches.push(s.file.clone()),
            None => out.push(TerrainClass {
                name: s.class.clone(),
                mu: mu as f64,
                patches: vec![s.file.clone()],
            }),
        }
    }
    out
}

/// One sampled episode.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeSpec {
    /// Episode number.
    pub index: usize,
    /// Terrain class.
    pub class: String,
    /// The class's μ.
    pub mu_class: f64,
    /// The ground's true μ.
    pub mu_true: f64,
    /// The patch shown to the network.
    pub patch: Option<PathBuf>,
    /// The network's μ̂ on the patch (filled by [`estimate_mu`]).
    pub mu_hat: Option<f64>,
    /// Seed of the episode's perturbation.
    pub seed: u32,
}

/// Samples `n` episodes over `classes` with seed `seed` and relative μ spread `spread`.
pub fn sample_episodes(
    classes: &[TerrainClass],
    n: usize,
    seed: u32,
    spread: f64,
) -> Vec<EpisodeSpec> {
    if classes.is_empty() {
        return Vec::new();
    }
    (0..n)
        .map(|i| {
            let h = |k: u32| hash4(seed, 0x3c7a, i as u32, k);
            let c =
                &classes[(unit_f32(h(0)) as f64 * classes.len() as f64) as usize % classes.len()];
            let patch = (!c.patches.is_empty()).then(|| {
                c.patches
                    [(unit_f32(h(1)) as f64 * c.patches.len() as f64) as usize % c.patches.len()]
                .clone()
            });
            let z = normal_f32(h(2), h(3)) as f64;
            let mu_true = (c.mu * (1.0 + spread * z)).clamp(MU_RANGE.0, MU_RANGE.1);
            EpisodeSpec {
                index: i,
                class: c.name.clone(),
                mu_class: c.mu,
                mu_true,
                patch,
                mu_hat: None,
                seed: h(4),
            }
        })
        .collect()
}

/// Which of the network's friction figures the estimated controller walks on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MuEstimate {
    /// μ̂, the friction head's estimate (right on average).
    Hat,
    /// μ_lo, the conservative bound the weights carry ([`crate::friction_bound`]).
    Lo,
}

/// Runs the network once over the distinct patches of `specs` (in batches of `batch`) and
/// sets each episode's estimate (μ̂ or μ_lo, `which`), clamped to [`MU_RANGE`]. An error
/// when the weights have no friction head, or no bound for [`MuEstimate::Lo`].
pub fn estimate_mu(
    engine: &mut Engine,
    specs: &mut [EpisodeSpec],
    batch: usize,
    which: MuEstimate,
) -> Result<()> {
    check_estimate(engine, which)?;
    let mut files: Vec<PathBuf> = specs.iter().filter_map(|s| s.patch.clone()).collect();
    files.sort();
    files.dedup();
    let mut mu = std::collections::HashMap::new();
    for chunk in files.chunks(batch.max(1)) {
        let imgs = chunk
            .iter()
            .map(|f| load_image(f))
            .collect::<Result<Vec<_>>>()?;
        let out = engine.run_images(&imgs)?;
        for (j, f) in chunk.iter().enumerate() {
            mu.insert(f.clone(), estimate_of(engine, &out, j, which)?);
        }
    }
    for s in specs.iter_mut() {
        s.mu_hat = s.patch.as_ref().and_then(|p| mu.get(p).copied());
    }
    Ok(())
}

/// An error when the weights cannot give `which`: no friction bound for [`MuEstimate::Lo`].
fn check_estimate(engine: &Engine, which: MuEstimate) -> Result<()> {
    if which == MuEstimate::Lo && engine.friction_bound().is_none() {
        return Err(crate::Error::Input(format!(
            "weights {}: no friction bound (metadata \"{}\"), so there is no μ_lo to walk on",
            engine.weights().origin,
            crate::friction_bound::META_KEY
        )));
    }
    Ok(())
}

/// Result `j`'s μ̂ (or μ_lo) clamped to [`MU_RANGE`]: the friction head is a regression, and
/// a μ ≤ 0 would make every MPC solve fail.
fn estimate_of(
    engine: &Engine,
    out: &crate::engine::BatchOutputs,
    j: usize,
    which: MuEstimate,
) -> Result<f64> {
    let m = match which {
        MuEstimate::Hat => out.friction(j),
        MuEstimate::Lo => out.friction_lo(j),
    }
    .ok_or_else(|| {
        crate::Error::Input(format!(
            "weights {}: no friction head, so the network cannot estimate μ",
            engine.weights().origin
        ))
    })?;
    Ok((m as f64).clamp(MU_RANGE.0, MU_RANGE.1))
}

/// The paper's rule for one walk: the smallest estimate (μ̂ or μ_lo, `which`) over the
/// patches of the ground ahead, each clamped to [`MU_RANGE`].
pub fn min_estimate(engine: &mut Engine, patches: &[PathBuf], which: MuEstimate) -> Result<f64> {
    check_estimate(engine, which)?;
    if patches.is_empty() {
        return Err(crate::Error::Input("no patch to estimate μ from".into()));
    }
    let imgs = patches
        .iter()
        .map(|p| load_image(p))
        .collect::<Result<Vec<_>>>()?;
    let out = engine.run_images(&imgs)?;
    (0..out.len()).try_fold(f64::INFINITY, |m, j| {
        Ok(m.min(estimate_of(engine, &out, j, which)?))
    })
}

/// The first patch of class `name` (case-insensitive) in the dataset at `data`, from its
/// validation, held-out or training rows in that order; `None` when it has none.
pub fn class_patch(data: &std::path::Path, name: &str) -> Result<Option<PathBuf>> {
    let ds = Dataset::open(data)?;
    let classes = classes_from_dataset(&ds, &["val", "heldout", "train"]);
    Ok(classes
        .iter()
        .find(|c| c.name.eq_ignore_ascii_case(name))
        .map(|c| c.patches[0].clone()))
}

/// Settings shared by all episodes.
#[derive(Clone, Debug)]
pub struct McConfig {
    /// The fixed controller's μ.
    pub mu_fixed: f64,
    /// Episode length, s.
    pub duration_s: f64,
    /// MPC cone shape.
    pub cone: Cone,
    /// Ground friction shape.
    pub friction: FrictionModel,
    /// Keep time series (for pictures).
    pub record_traces: bool,
}

/// The three controllers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// μ = `mu_fixed`.
    Fixed,
    /// μ = the network's μ̂.
    Estimated,
    /// μ = the true μ.
    Oracle,
}

/// One episode walked by the controllers.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// What was sampled.
    pub spec: EpisodeSpec,
    /// Fixed μ.
    pub fixed: EpisodeResult,
    /// Network μ̂ (none without a patch).
    pub estimated: Option<EpisodeResult>,
    /// True μ.
    pub oracle: EpisodeResult,
}

/// Walks every episode with the three controllers, in parallel; `progress` is called once
/// per finished episode-controller pair.
pub fn run(specs: &[EpisodeSpec], cfg: &McConfig, progress: &(dyn Fn() + Sync)) -> Vec<Outcome> {
    let jobs: Vec<(usize, ControllerKind)> = specs
        .iter()
        .enumerate()
        .flat_map(|(i, s)| {
            let mut v = vec![(i, ControllerKind::Fixed), (i, ControllerKind::Oracle)];
            if s.mu_hat.is_some() {
                v.push((i, ControllerKind::Estimated));
            }
            v
        })
        .collect();
    let results: Vec<((usize, ControllerKind), EpisodeResult)> = jobs
        .par_iter()
        .map(|&(i, kind)| {
            let s = &specs[i];
            let mu_used = match kind {
                ControllerKind::Fixed => cfg.mu_fixed,
                ControllerKind::Estimated => s.mu_hat.unwrap_or(cfg.mu_fixed),
                ControllerKind::Oracle => s.mu_true,
            };
            let mut e = EpisodeConfig::paper(s.mu_true, mu_used);
            e.cone = cfg.cone;
            e.friction = cfg.friction;
            e.duration_s = cfg.duration_s;
            e.seed = s.seed;
            e.record_trace = cfg.record_traces;
            let r = run_episode(&e);
            progress();
            ((i, kind), r)
        })
        .collect();
    let mut slots: Vec<[Option<EpisodeResult>; 3]> = vec![[None, None, None]; specs.len()];
    for ((i, kind), r) in results {
        slots[i][kind as usize] = Some(r);
    }
    specs
        .iter()
        .zip(slots)
        .map(|(s, [f, e, o])| Outcome {
            spec: s.clone(),
            fixed: f.expect("every episode runs the fixed controller"),
            estimated: e,
            oracle: o.expect("every episode runs the oracle"),
        })
        .collect()
}

/// Mean and standard deviation.
#[derive(Clone, Copy, Debug, Serialize, Default)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population).
    pub std: f64,
}

fn mean_std(v: &[f64]) -> MeanStd {
    if v.is_empty() {
        return MeanStd::default();
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    MeanStd {
        mean,
        std: var.sqrt(),
    }
}

/// One controller's row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct ControllerSummary {
    /// Episodes walked.
    pub episodes: usize,
    /// Fraction of episodes with the CoM above 0.25 m throughout.
    pub success_rate: f64,
    /// Mean of the episodes' slippage ratios.
    pub slippage_ratio: f64,
    /// Mean of the episodes' fractions of foot-contact steps in which a foot slid.
    pub slip_fraction: f64,
    /// Tracking cost normalised by the oracle's on the same episode, mean.
    pub tracking_cost: f64,
    /// … and its standard deviation.
    pub tracking_cost_std: f64,
    /// Effort cost normalised by the oracle's, mean.
    pub effort_cost: f64,
    /// … and its standard deviation.
    pub effort_cost_std: f64,
    /// MPC solves that failed, over all episodes.
    pub solver_failures: usize,
}

fn summarise_one(pairs: &[(&EpisodeResult, &EpisodeResult)]) -> ControllerSummary {
    let n = pairs.len().max(1) as f64;
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 1.0 };
    let track: Vec<f64> = pairs
        .iter()
        .map(|(r, o)| ratio(r.tracking_cost, o.tracking_cost))
        .collect();
    let effort: Vec<f64> = pairs
        .iter()
        .map(|(r, o)| ratio(r.effort_cost, o.effort_cost))
        .collect();
    let (t, e) = (mean_std(&track), mean_std(&effort));
    ControllerSummary {
        episodes: pairs.len(),
        success_rate: pairs.iter().filter(|(r, _)| r.success).count() as f64 / n,
        slippage_ratio: pairs.iter().map(|(r, _)| r.slippage_ratio).sum::<f64>() / n,
        slip_fraction: pairs.iter().map(|(r, _)| r.slip_fraction).sum::<f64>() / n,
        tracking_cost: t.mean,
        tracking_cost_std: t.std,
        effort_cost: e.mean,
        effort_cost_std: e.std,
        solver_failures: pairs.iter().map(|(r, _)| r.solver_failures).sum(),
    }
}

/// Per-class success rates.
#[derive(Clone, Debug, Serialize)]
pub struct ClassSummary {
    /// Class.
    pub class: String,
    /// Class μ.
    pub mu_class: f64,
    /// Episodes of the class.
    pub episodes: usize,
    /// Mean μ̂ over the class's episodes (none without patches).
    pub mu_hat_mean: Option<f64>,
    /// Success rate with fixed μ.
    pub fixed: f64,
    /// … with μ̂ (none without patches).
    pub estimated: Option<f64>,
    /// … with the true μ.
    pub oracle: f64,
}

/// The whole table.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Episodes sampled.
    pub episodes: usize,
    /// Fixed μ.
    pub fixed: ControllerSummary,
    /// Network μ̂, over the episodes that have a patch.
    pub estimated: Option<ControllerSummary>,
    /// True μ.
    pub oracle: ControllerSummary,
    /// Per class.
    pub classes: Vec<ClassSummary>,
}

/// Summarises outcomes into the table (costs normalised per episode by the oracle's).
pub fn summarise(outcomes: &[Outcome]) -> Report {
    let fixed: Vec<_> = outcomes.iter().map(|o| (&o.fixed, &o.oracle)).collect();
    let oracle: Vec<_> = outcomes.iter().map(|o| (&o.oracle, &o.oracle)).collect();
    let est: Vec<_> = outcomes
        .iter()
        .filter_map(|o| o.estimated.as_ref().map(|e| (e, &o.oracle)))
        .collect();
    let mut names: Vec<String> = Vec::new();
    for o in outcomes {
        if !names.contains(&o.spec.class) {
            names.push(o.spec.class.clone());
        }
    }
    let rate = |v: &[&EpisodeResult]| {
        v.iter().filter(|r| r.success).count() as f64 / v.len().max(1) as f64
    };
    let classes = names
        .into_iter()
        .map(|name| {
            let of: Vec<&Outcome> = outcomes.iter().filter(|o| o.spec.class == name).collect();
            let ests: Vec<&EpisodeResult> =
                of.iter().filter_map(|o| o.estimated.as_ref()).collect();
            let hats: Vec<f64> = of.iter().filter_map(|o| o.spec.mu_hat).collect();
            ClassSummary {
                class: name,
                mu_class: of[0].spec.mu_class,
                episodes: of.len(),
                mu_hat_mean: (!hats.is_empty())
                    .then(|| hats.iter().sum::<f64>() / hats.len() as f64),
                fixed: rate(&of.iter().map(|o| &o.fixed).collect::<Vec<_>>()),
                estimated: (!ests.is_empty()).then(|| rate(&ests)),
                oracle: rate(&of.iter().map(|o| &o.oracle).collect::<Vec<_>>()),
            }
        })
        .collect();
    Report {
        episodes: outcomes.len(),
        fixed: summarise_one(&fixed),
        estimated: (!est.is_empty()).then(|| summarise_one(&est)),
        oracle: summarise_one(&oracle),
        classes,
    }
}

/// Width of `s` in terminal columns: combining marks (the hat of μ̂) take none.
fn columns(s: &str) -> usize {
    s.chars()
        .filter(|c| !('\u{0300}'..='\u{036F}').contains(c))
        .count()
}

/// Rows of cells as aligned text: the first column left-aligned, the others right-aligned,
/// each as wide as its widest cell (in columns, so `μ̂` and `±` do not shift a row).
fn text_table(rows: &[Vec<String>]) -> String {
    let n = rows.iter().map(Vec::len).max().unwrap_or(0);
    let width: Vec<usize> = (0..n)
        .map(|j| {
            rows.iter()
                .filter_map(|r| r.get(j))
                .map(|c| columns(c))
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    for r in rows {
        let mut line = String::new();
        for (j, c) in r.iter().enumerate() {
            let pad = " ".repeat(width[j] - columns(c));
            if j == 0 {
                line.push_str(c);
                line.push_str(&pad);
            } else {
                line.push_str("  ");
                line.push_str(&pad);
                line.push_str(c);
            }
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

impl Report {
    /// The controllers' table and the per-class table, aligned, for a terminal.
    pub fn table(&self, mu_fixed: f64) -> String {
        let na = || "n/a".to_string();
        let row = |name: &str, f: &dyn Fn(&ControllerSummary) -> String| {
            vec![
                name.to_string(),
                f(&self.fixed),
                self.estimated.as_ref().map(f).unwrap_or_else(na),
                f(&self.oracle),
            ]
        };
        let controllers = vec![
            vec![
                "metric".to_string(),
                format!("fixed μ = {mu_fixed}"),
                "estimated μ̂".to_string(),
                "oracle".to_string(),
            ],
            row("success rate (%)", &|s| {
                format!("{:.1}", 100.0 * s.success_rate)
            }),
            row("slippage ratio |f_t|/f_n", &|s| {
                format!("{:.3}", s.slippage_ratio)
            }),
            row("feet sliding (% of contacts)", &|s| {
                format!("{:.1}", 100.0 * s.slip_fraction)
            }),
            row("tracking cost (÷ oracle)", &|s| {
                format!("{:.2} ± {:.2}", s.tracking_cost, s.tracking_cost_std)
            }),
            row("effort cost (÷ oracle)", &|s| {
                format!("{:.2} ± {:.2}", s.effort_cost, s.effort_cost_std)
            }),
            row("MPC solve failures", &|s| format!("{}", s.solver_failures)),
        ];
        let mut classes = vec![[
            "class",
            "μ",
            "episodes",
            "μ̂ mean",
            "fixed %",
            "estimated %",
            "oracle %",
        ]
        .map(String::from)
        .to_vec()];
        for c in &self.classes {
            classes.push(vec![
                c.class.clone(),
                format!("{:.2}", c.mu_class),
                c.episodes.to_string(),
                c.mu_hat_mean.map(|m| format!("{m:.3}")).unwrap_or_else(na),
                format!("{:.1}", 100.0 * c.fixed),
                c.estimated
                    .map(|e| format!("{:.1}", 100.0 * e))
                    .unwrap_or_else(na),
                format!("{:.1}", 100.0 * c.oracle),
            ]);
        }
        format!("{}\n{}", text_table(&controllers), text_table(&classes))
    }
}

#[cfg(test)]
mod table_tests {
    use super::*;

    #[test]
    fn table_columns_line_up_in_terminal_columns() {
        let rows = vec![
            vec!["μ̂ mean".to_string(), "1.00 ± 0.10".to_string()],
            vec!["a".to_string(), "12.50 ± 124.40".to_string()],
        ];
        let t = text_table(&rows);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(columns(lines[0]), columns(lines[1]), "{t}");
        assert_eq!(lines[1], format!("a{}12.50 ± 124.40", " ".repeat(7)));
        assert_eq!(columns("μ̂"), 1);
    }
}
