//! `rsnet quadruped run` (one episode), `rsnet quadruped-mc` (paper Table III) and
//! `rsnet bench mpc`.

use crate::cli::common::{progress_bar, WeightsArgs};
use crate::engine::{BackendChoice, Engine};
use crate::finetune::Dataset;
use crate::quadruped::episode::{quantile, run_episode, EpisodeConfig, EpisodeResult};
use crate::quadruped::model::Robot;
use crate::quadruped::montecarlo::{self, McConfig, TerrainClass};
use crate::quadruped::mpc::{Cone, ExampleProblem, Mpc, MpcConfig};
use crate::quadruped::plot;
use crate::quadruped::sim::FrictionModel;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// `rsnet quadruped …`.
#[derive(clap::Subcommand, Debug)]
pub enum QuadrupedCommand {
    /// Simulate one trot episode and print its metrics.
    Run(RunArgs),
}

/// Which μ the controller's friction cone uses.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerArg {
    /// `--mu-fixed`.
    Fixed,
    /// The network's μ̂ (the minimum over the patches given).
    Estimated,
    /// The true μ.
    Oracle,
}

/// MPC friction constraint.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConeArg {
    /// √(fx² + fy²) ≤ μ fz (second-order cone).
    Exact,
    /// |fx|, |fy| ≤ μ fz.
    Pyramid,
}

impl From<ConeArg> for Cone {
    fn from(c: ConeArg) -> Cone {
        match c {
            ConeArg::Exact => Cone::Exact,
            ConeArg::Pyramid => Cone::Pyramid,
        }
    }
}

/// The ground's friction shape.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrictionArg {
    /// ‖f_t‖ ≤ μ f_n.
    Cone,
    /// |f_x|, |f_y| ≤ μ f_n (PyBullet's default).
    Box,
}

impl From<FrictionArg> for FrictionModel {
    fn from(f: FrictionArg) -> FrictionModel {
        match f {
            FrictionArg::Cone => FrictionModel::Cone,
            FrictionArg::Box => FrictionModel::Box,
        }
    }
}

/// Arguments of `rsnet quadruped run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// Terrain class: its μ is the true μ (from the built-in table), and without --image
    /// its first patch in --data is what the network sees.
    #[arg(long)]
    pub terrain: Option<String>,
    /// RGB patch(es) of the ground the network estimates μ̂ from (minimum over them).
    #[arg(long, num_args = 1..)]
    pub image: Vec<PathBuf>,
    /// The ground's true μ (overrides the class's).
    #[arg(long, allow_hyphen_values = true)]
    pub mu_true: Option<f64>,
    /// Which μ the MPC's cone uses.
    #[arg(long, value_enum, default_value_t = ControllerArg::Estimated)]
    pub controller: ControllerArg,
    /// μ of the fixed controller.
    #[arg(long, default_value_t = 0.5, allow_hyphen_values = true)]
    pub mu_fixed: f64,
    /// MPC friction constraint.
    #[arg(long, value_enum, default_value_t = ConeArg::Exact)]
    pub cone: ConeArg,
    /// The ground's friction shape.
    #[arg(long, value_enum, default_value_t = FrictionArg::Cone)]
    pub friction: FrictionArg,
    /// Simulated time, s.
    #[arg(long, default_value_t = 6.0, allow_hyphen_values = true)]
    pub duration: f64,
    /// Seed of the initial perturbation.
    #[arg(long, default_value_t = 0)]
    pub seed: u32,
    /// Dataset directory searched for a --terrain patch.
    #[arg(long, default_value = "data/test_subset")]
    pub data: PathBuf,
    /// Print the metrics as one JSON object (the last line).
    #[arg(long)]
    pub json: bool,
    /// Write CoM height, forward velocity and slip ratio against time to this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    /// Weights for μ̂.
    pub weights: WeightsArgs,
}

/// `--mu-estimate` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum MuEstimateArg {
    /// The friction head's μ̂.
    Hat,
    /// The conservative bound μ_lo.
    Lo,
}

/// Arguments of `rsnet quadruped-mc`.
#[derive(clap::Args, Debug)]
pub struct McArgs {
    /// Episodes (each walked by the three controllers).
    #[arg(long, default_value_t = 1000)]
    pub episodes: usize,
    /// Sampling seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u32,
    /// Dataset whose validation and held-out rows give the classes, μ and patches.
    #[arg(long, default_value = "data/test_subset")]
    pub data: PathBuf,
    /// Only these classes; a class the data lacks takes its μ from the built-in table and
    /// is walked by the fixed and oracle controllers only (no patch to estimate from).
    #[arg(long, value_delimiter = ',')]
    pub terrain: Vec<String>,
    /// μ of the fixed controller.
    #[arg(long, default_value_t = 0.5, allow_hyphen_values = true)]
    pub mu_fixed: f64,
    /// What the estimated controller walks on: the network's μ̂ (`hat`) or its conservative
    /// bound μ_lo (`lo`, from the weights' `friction_lower` margins).
    #[arg(long, value_enum, default_value_t = MuEstimateArg::Hat)]
    pub mu_estimate: MuEstimateArg,
    /// Relative spread s of the true μ: class μ × (1 + s·N(0,1)), clamped to [0.05, 1].
    #[arg(long, default_value_t = 0.1)]
    pub spread: f64,
    /// Simulated time per episode, s.
    #[arg(long, default_value_t = 4.0, allow_hyphen_values = true)]
    pub duration: f64,
    /// MPC friction constraint.
    #[arg(long, value_enum, default_value_t = ConeArg::Exact)]
    pub cone: ConeArg,
    /// The ground's friction shape.
    #[arg(long, value_enum, default_value_t = FrictionArg::Cone)]
    pub friction: FrictionArg,
    /// Print the table as JSON (the last line).
    #[arg(long)]
    pub json: bool,
    /// Write pictures into this directory (CoM traces on the lowest-μ class, per-class
    /// success, and one failed episode of the estimated controller if any).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    /// Weights for μ̂.
    pub weights: WeightsArgs,
}

/// Arguments of `rsnet bench mpc`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// MPC friction constraint.
    #[arg(long, value_enum, default_value_t = ConeArg::Exact)]
    pub cone: ConeArg,
    /// Timed solves (after 20 warm-up solves).
    #[arg(long, default_value_t = 500)]
    pub iters: usize,
    /// Friction coefficient of the problem.
    #[arg(long, default_value_t = 0.5)]
    pub mu: f64,
    /// Clarabel's default settings (equilibration and iterative refinement on).
    #[arg(long)]
    pub default_settings: bool,
}

/// Runs `rsnet quadruped …`.
pub fn run(cmd: QuadrupedCommand) -> Result<()> {
    match cmd {
        QuadrupedCommand::Run(a) => run_one(a),
    }
}

fn check_mu(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 && v <= 2.0 {
        Ok(())
    } else {
        Err(Error::Input(format!(
            "--{name} must be in (0, 2] (got {v})"
        )))
    }
}

fn check_duration(v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 && v <= 600.0 {
        Ok(())
    } else {
        Err(Error::Input(format!(
            "--duration must be in (0, 600] s (got {v})"
        )))
    }
}

fn cpu_engine(w: &WeightsArgs) -> Result<Engine> {
    Engine::new(w.load()?, BackendChoice::Cpu)
}

fn run_one(a: RunArgs) -> Result<()> {
    check_mu("mu-fixed", a.mu_fixed)?;
    check_duration(a.duration)?;
    let class_mu = match &a.terrain {
        Some(t) => Some(montecarlo::builtin_mu(t).ok_or_else(|| {
            Error::Input(format!(
                "--terrain {t:?}: unknown class; known: {}",
                known_classes()
            ))
        })?),
        None => None,
    };
    let mu_true = match (a.mu_true, class_mu) {
        (Some(m), _) => m,
        (None, Some(m)) => m,
        (None, None) => {
            return Err(Error::Input(
                "give --terrain CLASS or --mu-true M (the ground's true friction coefficient)"
                    .into(),
            ))
        }
    };
    check_mu("mu-true", mu_true)?;
    let mut images = a.image.clone();
    let mut mu_hat = None;
    if a.controller == ControllerArg::Estimated {
        if images.is_empty() {
            let t = a.terrain.as_deref().ok_or_else(|| {
                Error::Input("--controller estimated needs --image PATCH or --terrain CLASS (μ̂ comes from a patch)".into())
            })?;
            let p = montecarlo::class_patch(&a.data, t)?.ok_or_else(|| {
                Error::Input(format!(
                    "--controller estimated: dataset {} has no patch of class {t:?}, so the network cannot be asked; give --image PATCH, or use --controller fixed|oracle",
                    a.data.display()
                ))
            })?;
            images.push(p);
        }
        let mut engine = cpu_engine(&a.weights)?;
        mu_hat = Some(montecarlo::min_estimate(
            &mut engine,
            &images,
            montecarlo::MuEstimate::Hat,
        )?);
    }
    let mu_used = match a.controller {
        ControllerArg::Fixed => a.mu_fixed,
        ControllerArg::Oracle => mu_true,
        ControllerArg::Estimated => mu_hat.unwrap_or(a.mu_fixed),
    };
    let mut cfg = EpisodeConfig::paper(mu_true, mu_used);
    cfg.cone = a.cone.into();
    cfg.friction = a.friction.into();
    cfg.duration_s = a.duration;
    cfg.seed = a.seed;
    cfg.record_trace = a.plot.is_some();
    let r = run_episode(&cfg);
    if let Some(p) = &a.plot {
        let name = format!("{:?} μ = {mu_used:.3}", a.controller).to_lowercase();
        let title = format!(
            "Trot on {} (true μ {mu_true:.3}), {name}: {}",
            a.terrain.as_deref().unwrap_or("ground"),
            if r.success {
                "walks".to_string()
            } else {
                format!("falls at {:.2} s", r.fell_at_s.unwrap_or(0.0))
            }
        );
        let tr = r.trace.as_ref().expect("trace recorded");
        let colour = match a.controller {
            ControllerArg::Fixed => 0,
            ControllerArg::Estimated => 1,
            ControllerArg::Oracle => 2,
        };
        plot::traces_png(
            p,
            &title,
            &[(name.as_str(), colour, tr)],
            Some(mu_true),
            (0.32, 0.5),
        )?;
        eprintln!("rsnet: wrote {}", p.display());
    }
    if a.json {
        let mut v = serde_json::to_value(&r).map_err(|e| Error::Other(e.to_string()))?;
        let o = v.as_object_mut().expect("struct serialises to an object");
        o.insert(
            "controller".into(),
            format!("{:?}", a.controller).to_lowercase().into(),
        );
        o.insert("cone".into(), Cone::from(a.cone).name().into());
        o.insert("terrain".into(), a.terrain.clone().into());
        o.insert("mu_hat".into(), mu_hat.into());
        o.insert(
            "images".into(),
            images
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .into(),
        );
        println!("{v}");
    } else {
        print_one(&r);
    }
    Ok(())
}

fn known_classes() -> String {
    montecarlo::BUILTIN_MU
        .iter()
        .map(|c| c.0)
        .collect::<Vec<_>>()
        .join(", ")
}

fn print_one(r: &EpisodeResult) {
    println!(
        "{}: μ_true {:.3}, μ_used {:.3}; min CoM height {:.3} m, mean forward velocity {:.3} m/s",
        match r.fell_at_s {
            None => "walked".to_string(),
            Some(t) => format!("fell at {t:.2} s"),
        },
        r.mu_true,
        r.mu_used,
        r.min_com_height_m,
        r.mean_forward_velocity_mps
    );
    println!(
        "slippage ratio {:.3} (feet sliding in {:.1} % of contact steps); tracking {:.3}, effort {:.0} N²",
        r.slippage_ratio,
        100.0 * r.slip_fraction,
        r.tracking_cost,
        r.effort_cost
    );
    println!(
        "{} MPC solves, {} failed; solve median {:.3} ms, p99 {:.3} ms; max cone violation {:.2e} N",
        r.solves, r.solver_failures, r.solve_ms_median, r.solve_ms_p99, r.max_cone_violation
    );
}

/// Runs `rsnet quadruped-mc`.
pub fn run_mc(a: McArgs) -> Result<()> {
    check_mu("mu-fixed", a.mu_fixed)?;
    check_duration(a.duration)?;
    if a.episodes == 0 || a.episodes > 1_000_000 {
        return Err(Error::Input(format!(
            "--episodes must be in 1..=1000000 (got {})",
            a.episodes
        )));
    }
    if !(a.spread.is_finite() && (0.0..=1.0).contains(&a.spread)) {
        return Err(Error::Input(format!(
            "--spread must be in [0, 1] (got {})",
            a.spread
        )));
    }
    let ds = Dataset::open(&a.data)?;
    let mut classes = montecarlo::classes_from_dataset(&ds, &["val", "heldout"]);
    if classes.is_empty() {
        return Err(Error::Input(format!(
            "dataset {}: no val or heldout rows with a mu column",
            a.data.display()
        )));
    }
    if !a.terrain.is_empty() {
        let mut chosen = Vec::new();
        for t in &a.terrain {
            match classes.iter().find(|c| c.name.eq_ignore_ascii_case(t)) {
                Some(c) => chosen.push(c.clone()),
                None => match montecarlo::builtin_mu(t) {
                    Some(mu) => {
                        eprintln!("rsnet: class {t}: no patches in {}, μ {mu} from the built-in table; only the fixed and oracle controllers walk it", a.data.display());
                        chosen.push(TerrainClass {
                            name: t.clone(),
                            mu,
                            patches: vec![],
                        })
                    }
                    None => {
                        return Err(Error::Input(format!(
                            "--terrain {t:?}: not in {} and not in the built-in table ({})",
                            a.data.display(),
                            known_classes()
                        )))
                    }
                },
            }
        }
        classes = chosen;
    }
    let mut specs = montecarlo::sample_episodes(&classes, a.episodes, a.seed, a.spread);
    let mut weights_origin = None;
    if specs.iter().any(|s| s.patch.is_some()) {
        let mut engine = cpu_engine(&a.weights)?;
        weights_origin = Some((
            engine.weights().origin.clone(),
            engine.weights().meta.trained,
        ));
        let which = match a.mu_estimate {
            MuEstimateArg::Hat => montecarlo::MuEstimate::Hat,
            MuEstimateArg::Lo => montecarlo::MuEstimate::Lo,
        };
        eprintln!(
            "rsnet: estimating {} for the episodes' patches on the CPU",
            if which == montecarlo::MuEstimate::Lo {
                "μ_lo"
            } else {
                "μ̂"
            }
        );
        montecarlo::estimate_mu(&mut engine, &mut specs, 16, which)?;
    }
    let cfg = McConfig {
        mu_fixed: a.mu_fixed,
        duration_s: a.duration,
        cone: a.cone.into(),
        friction: a.friction.into(),
        record_traces: false,
    };
    let jobs: usize = specs.iter().map(|s| 2 + s.mu_hat.is_some() as usize).sum();
    let bar = progress_bar(jobs as u64, "quadruped-mc", "episodes");
    let t0 = std::time::Instant::now();
    let outcomes = montecarlo::run(&specs, &cfg, &|| bar.inc(1));
    bar.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let report = montecarlo::summarise(&outcomes);
    print_table(&report, a.mu_fixed, wall, jobs);
    if let Some(dir) = &a.plot {
        mc_plots(dir, &outcomes, &report, &cfg)?;
    }
    if a.json {
        let failures: Vec<serde_json::Value> = outcomes
            .iter()
            .flat_map(|o| {
                [("fixed", Some(&o.fixed)), ("estimated", o.estimated.as_ref()), ("oracle", Some(&o.oracle))]
                    .into_iter()
                    .filter_map(move |(name, r)| {
                        let r = r?;
                        (!r.success).then(|| serde_json::json!({
                            "episode": o.spec.index, "class": o.spec.class, "controller": name,
                            "mu_true": o.spec.mu_true, "mu_hat": o.spec.mu_hat, "mu_used": r.mu_used,
                            "fell_at_s": r.fell_at_s,
                        }))
                    })
            })
            .take(200)
            .collect();
        let v = serde_json::json!({
            "episodes": report.episodes,
            "fixed": report.fixed,
            "estimated": report.estimated,
            "oracle": report.oracle,
            "classes": report.classes,
            "mu_fixed": a.mu_fixed,
            "mu_estimate": format!("{:?}", a.mu_estimate).to_lowercase(),
            "spread": a.spread,
            "duration_s": a.duration,
            "cone": Cone::from(a.cone).name(),
            "data": a.data.display().to_string(),
            "weights": weights_origin.as_ref().map(|w| w.0.clone()),
            "weights_trained": weights_origin.as_ref().map(|w| w.1),
            "wall_s": wall,
            "failures": failures,
        });
        println!("{v}");
    }
    Ok(())
}

fn print_table(r: &montecarlo::Report, mu_fixed: f64, wall: f64, jobs: usize) {
    println!(
        "{} episodes × controllers ({jobs} simulations) in {wall:.1} s",
        r.episodes
    );
    print!("{}", r.table(mu_fixed));
}

/// Re-runs one episode of `o` with traces for each controller and plots them.
fn plot_outcome(path: &Path, title: &str, o: &montecarlo::Outcome, cfg: &McConfig) -> Result<()> {
    let mut runs: Vec<(String, usize, EpisodeResult)> = Vec::new();
    let mut add = |name: String, colour: usize, mu_used: f64| {
        let mut e = EpisodeConfig::paper(o.spec.mu_true, mu_used);
        e.cone = cfg.cone;
        e.friction = cfg.friction;
        e.duration_s = cfg.duration_s;
        e.seed = o.spec.seed;
        e.record_trace = true;
        runs.push((name, colour, run_episode(&e)));
    };
    add(format!("fixed μ = {}", cfg.mu_fixed), 0, cfg.mu_fixed);
    if let Some(h) = o.spec.mu_hat {
        add(format!("estimated (network) μ = {h:.3}"), 1, h);
    }
    add(
        format!("oracle μ = {:.3}", o.spec.mu_true),
        2,
        o.spec.mu_true,
    );
    let series: Vec<(&str, usize, &crate::quadruped::episode::Trace)> = runs
        .iter()
        .map(|(n, c, r)| (n.as_str(), *c, r.trace.as_ref().expect("trace recorded")))
        .collect();
    plot::traces_png(path, title, &series, Some(o.spec.mu_true), (0.32, 0.5))?;
    eprintln!("rsnet: wrote {}", path.display());
    Ok(())
}

fn mc_plots(
    dir: &Path,
    outcomes: &[montecarlo::Outcome],
    report: &montecarlo::Report,
    cfg: &McConfig,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    if let Some(low) = outcomes
        .iter()
        .min_by(|a, b| a.spec.mu_class.total_cmp(&b.spec.mu_class))
    {
        let title = format!(
            "CoM on {} (class μ {:.2}, true μ {:.3}), episode {}",
            low.spec.class, low.spec.mu_class, low.spec.mu_true, low.spec.index
        );
        plot_outcome(&dir.join("com_height_low_friction.png"), &title, low, cfg)?;
    }
    let p = dir.join("success_by_class.png");
    plot::class_success_png(&p, report, cfg.mu_fixed)?;
    eprintln!("rsnet: wrote {}", p.display());
    if let Some(f) = outcomes
        .iter()
        .find(|o| o.estimated.as_ref().is_some_and(|e| !e.success))
    {
        let title = format!(
            "A failed estimated episode: {} {}, true μ {:.3}, μ̂ {:.3}",
            f.spec.class,
            f.spec.index,
            f.spec.mu_true,
            f.spec.mu_hat.unwrap_or(f64::NAN)
        );
        plot_outcome(&dir.join("estimated_failure.png"), &title, f, cfg)?;
    }
    Ok(())
}

/// Runs `rsnet bench mpc`.
pub fn bench(a: BenchArgs) -> Result<()> {
    check_mu("mu", a.mu)?;
    if a.iters == 0 {
        return Err(Error::Input("--iters must be at least 1".into()));
    }
    let robot = Robot::go1();
    let mut cfg = MpcConfig::paper();
    cfg.cone = a.cone.into();
    cfg.fast_solver = !a.default_settings;
    let ex = ExampleProblem::trot(&robot, cfg.horizon);
    let mpc = Mpc::new(robot, cfg.clone());
    let problem = ex.problem(a.mu);
    let (mut build, mut solve) = (Vec::new(), Vec::new());
    let mut variables = 0;
    for i in 0..a.iters + 20 {
        let t0 = std::time::Instant::now();
        let qp = mpc.build(&problem).map_err(Error::Other)?;
        let t1 = std::time::Instant::now();
        let r = qp
            .solve(cfg.fast_solver)
            .map_err(|e| Error::Other(format!("bench problem: {e}")))?;
        let t2 = std::time::Instant::now();
        std::hint::black_box(r);
        variables = qp.variables();
        if i >= 20 {
            build.push((t1 - t0).as_secs_f64() * 1e3);
            solve.push((t2 - t1).as_secs_f64() * 1e3);
        }
    }
    eprintln!(
        "rsnet bench mpc: {} cone, μ {}, {variables} force variables, {} settings, {} solves",
        Cone::from(a.cone).name(),
        a.mu,
        if a.default_settings {
            "Clarabel default"
        } else {
            "fast (no equilibration, no iterative refinement)"
        },
        a.iters
    );
    #[derive(serde::Serialize)]
    struct Out {
        what: &'static str,
        cone: &'static str,
        mu: f64,
        variables: usize,
        fast_solver: bool,
        iters: usize,
        median_ms: f64,
        p99_ms: f64,
        build_ms: f64,
    }
    let out = Out {
        what: "mpc",
        cone: Cone::from(a.cone).name(),
        mu: a.mu,
        variables,
        fast_solver: cfg.fast_solver,
        iters: a.iters,
        median_ms: quantile(&solve, 0.5),
        p99_ms: quantile(&solve, 0.99),
        build_ms: quantile(&build, 0.5),
    };
    println!(
        "{}",
        serde_json::to_string(&out).map_err(|e| Error::Other(e.to_string()))?
    );
    Ok(())
}
