//! One episode: the controller walks the simulated robot on ground of a given true μ for a
//! fixed time, and the episode's metrics (the project's own definitions, stated in the
//! README) are collected.

use super::controller::{Controller, ControllerConfig};
use super::model::{Robot, GRAVITY};
use super::mpc::{cone_violation, Cone, SolveStatus};
use super::sim::{FrictionModel, Sim, SimParams};
use crate::rng::{hash4, normal_f32};
use nalgebra::Vector3;
use serde::Serialize;

/// CoM height below which the robot has fallen, m (the paper's success criterion).
pub const FALL_HEIGHT: f64 = 0.25;

/// Contacts with less normal force than this (N) are not counted in the slippage ratio.
const MIN_NORMAL_N: f64 = 1.0;

/// Simulated time kept after a fall (for the pictures), s.
const AFTER_FALL_S: f64 = 0.5;

/// What one episode runs.
#[derive(Clone, Debug)]
pub struct EpisodeConfig {
    /// The ground's friction coefficient.
    pub mu_true: f64,
    /// The friction coefficient the controller's cone uses.
    pub mu_used: f64,
    /// Cone shape in the MPC.
    pub cone: Cone,
    /// Friction shape of the ground.
    pub friction: FrictionModel,
    /// Simulated time, s.
    pub duration_s: f64,
    /// Seed of the initial perturbation.
    pub seed: u32,
    /// Keep the time series (for plots).
    pub record_trace: bool,
    /// The controller.
    pub controller: ControllerConfig,
}

impl EpisodeConfig {
    /// The paper's trot task on ground `mu_true` with a controller assuming `mu_used`.
    pub fn paper(mu_true: f64, mu_used: f64) -> EpisodeConfig {
        EpisodeConfig {
            mu_true,
            mu_used,
            cone: Cone::Exact,
            friction: FrictionModel::Cone,
            duration_s: 6.0,
            seed: 0,
            record_trace: false,
            controller: ControllerConfig::paper(),
        }
    }
}

/// Time series of one episode, one sample per `TRACE_EVERY` control steps.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Trace {
    /// Time, s.
    pub t: Vec<f64>,
    /// CoM height, m.
    pub com_z: Vec<f64>,
    /// Forward (world x) velocity, m/s.
    pub vel_x: Vec<f64>,
    /// Mean |f_t|/f_n over the feet in contact (NaN when none is).
    pub slip_ratio: Vec<f64>,
}

const TRACE_EVERY: usize = 10;

/// The metrics of one episode.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeResult {
    /// CoM height stayed above 0.25 m throughout.
    pub success: bool,
    /// When the CoM first went below 0.25 m, s.
    pub fell_at_s: Option<f64>,
    /// Lowest CoM height, m.
    pub min_com_height_m: f64,
    /// Mean forward velocity over the episode, m/s.
    pub mean_forward_velocity_mps: f64,
    /// The ground's μ.
    pub mu_true: f64,
    /// The controller's μ.
    pub mu_used: f64,
    /// Mean over control steps and feet in contact of |f_t|/f_n of the ground forces.
    pub slippage_ratio: f64,
    /// Fraction of foot-contact steps in which the foot slid.
    pub slip_fraction: f64,
    /// Mean over control steps of (x − x_ref)ᵀQ(x − x_ref) with the MPC's Q.
    pub tracking_cost: f64,
    /// Mean over control steps of Σ‖f_i‖² of the commanded stance forces, N².
    pub effort_cost: f64,
    /// MPC solves.
    pub solves: usize,
    /// Solves that failed (the fallback forces were used).
    pub solver_failures: usize,
    /// The first failure's reason.
    pub first_failure: Option<String>,
    /// Median solve time (build + Clarabel), ms.
    pub solve_ms_median: f64,
    /// 99th percentile solve time, ms.
    pub solve_ms_p99: f64,
    /// Largest ‖f_t‖ − μ_used·f_z over the commanded stance forces of all solves, N.
    pub max_cone_violation: f64,
    /// Simulated time, s (shorter than asked when the robot fell).
    pub simulated_s: f64,
    /// The time series, when asked for.
    #[serde(skip)]
    pub trace: Option<Trace>,
}

/// The `q`-quantile of `v` (nearest rank; 0 for none).
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let i = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    s[i]
}

/// Runs one episode. Deterministic for a configuration.
pub fn run_episode(cfg: &EpisodeConfig) -> EpisodeResult {
    let robot = Robot::go1();
    let mut params = SimParams::new(cfg.mu_true);
    params.friction = cfg.friction;
    let mut ctl_cfg = cfg.controller.clone();
    ctl_cfg.mpc.cone = cfg.cone;
    let weights = ctl_cfg.mpc.state_weights;
    let reference = ctl_cfg.reference;
    let mut sim = Sim::standing(robot.clone(), params, robot.stand_height);
    // A seeded small perturbation, so episodes differ: body velocity and spin.
    let n =
        |i: u32| normal_f32(hash4(cfg.seed, 0x51a7, i, 0), hash4(cfg.seed, 0x51a7, i, 1)) as f64;
    sim.body.vel = Vector3::new(0.05 * n(0), 0.05 * n(1), 0.0);
    sim.body.ang_mom = robot.inertia * Vector3::new(0.1 * n(2), 0.1 * n(3), 0.1 * n(4));
    let mut ctl = Controller::new(robot, ctl_cfg);

    let steps = (cfg.duration_s / sim.params().dt).round() as usize;
    let mut trace = cfg.record_trace.then(Trace::default);
    let (mut slip_sum, mut slip_n, mut slid_n) = (0.0, 0usize, 0usize);
    let (mut track_sum, mut effort_sum, mut vx_sum) = (0.0, 0.0, 0.0);
    let mut min_z = f64::INFINITY;
    let mut fell_at = None;
    let mut solve_ms = Vec::new();
    let (mut failures, mut first_failure) = (0usize, None);
    let mut max_viol = f64::NEG_INFINITY;
    let mut done = 0usize;
    for step in 0..steps {
        let t = sim.t;
        let state = sim.body_state();
        let (cmds, sol) = ctl.update(t, &state, &sim.foot_positions(), cfg.mu_used);
        if let Some(sol) = &sol {
            solve_ms.push(sol.build_ms + sol.solve_ms);
            if let SolveStatus::Failed(why) = &sol.status {
                failures += 1;
                first_failure.get_or_insert_with(|| format!("t = {t:.3} s: {why}"));
            } else {
                let now = ctl.config().gait.contacts(t);
                if let Some(v) = cone_violation(&sol.forces[0], &now, cfg.mu_used) {
                    max_viol = max_viol.max(v);
                }
            }
        }
        let mut effort = 0.0;
        for c in &cmds {
            if let super::sim::LegCommand::Stance { force } = c {
                effort += force.norm_squared();
            }
        }
        sim.step(&cmds);
        done = step + 1;

        // Metrics on the state after the step.
        let s = sim.body_state();
        let (c, sn) = (s.rpy.z.cos(), s.rpy.z.sin());
        let xr = [
            0.0,
            0.0,
            s.rpy.z,
            s.pos.x,
            s.pos.y,
            reference.height,
            0.0,
            0.0,
            reference.yaw_rate,
            c * reference.vel_x - sn * reference.vel_y,
            sn * reference.vel_x + c * reference.vel_y,
            0.0,
            GRAVITY,
        ];
        let x = s.to_x(GRAVITY);
        track_sum += (0..13)
            .map(|i| weights[i] * (x[i] - xr[i]).powi(2))
            .sum::<f64>();
        effort_sum += effort;
        vx_sum += s.vel.x;
        min_z = min_z.min(s.pos.z);
        let (mut rs, mut rn) = (0.0, 0usize);
        for f in &sim.feet {
            let g = f.ground_force;
            if g.z > MIN_NORMAL_N {
                let r = g.xy().norm() / g.z;
                rs += r;
                rn += 1;
                slid_n += f.slipped as usize;
            }
        }
        slip_sum += rs;
        slip_n += rn;
        if let Some(tr) = trace.as_mut() {
            if step % TRACE_EVERY == 0 {
                tr.t.push(sim.t);
                tr.com_z.push(s.pos.z);
                tr.vel_x.push(s.vel.x);
                tr.slip_ratio
                    .push(if rn > 0 { rs / rn as f64 } else { f64::NAN });
            }
        }
        if fell_at.is_none() && s.pos.z < FALL_HEIGHT {
            fell_at = Some(sim.t);
        }
        let body_down = s.pos.z < 0.05 || !s.pos.z.is_finite();
        if body_down || fell_at.is_some_and(|f| sim.t > f + AFTER_FALL_S) {
            break;
        }
    }
    let nd = done.max(1) as f64;
    EpisodeResult {
        success: fell_at.is_none(),
        fell_at_s: fell_at,
        min_com_height_m: min_z,
        mean_forward_velocity_mps: vx_sum / nd,
        mu_true: cfg.mu_true,
        mu_used: cfg.mu_used,
        slippage_ratio: if slip_n > 0 {
            slip_sum / slip_n as f64
        } else {
            0.0
        },
        slip_fraction: if slip_n > 0 {
            slid_n as f64 / slip_n as f64
        } else {
            0.0
        },
        tracking_cost: track_sum / nd,
        effort_cost: effort_sum / nd,
        solves: solve_ms.len(),
        solver_failures: failures,
        first_failure,
        solve_ms_median: quantile(&solve_ms, 0.5),
        solve_ms_p99: quantile(&solve_ms, 0.99),
        max_cone_violation: if max_viol.is_finite() { max_viol } else { 0.0 },
        simulated_s: sim.t,
        trace,
    }
}
