//! The locomotion controller: gait schedule + convex MPC for the stance feet + Raibert
//! footholds and swing paths for the others. [`Controller::update`] is called every control
//! step (1 kHz); the MPC is re-solved every `mpc_period_s` and whenever a foot touches down
//! or lifts off, and its first step's forces are held in between.

use super::gait::{raibert_foothold, swing_path, Gait};
use super::model::{BodyState, Robot};
use super::mpc::{Mpc, MpcConfig, MpcProblem, MpcSolution, Reference};
use super::sim::LegCommand;
use nalgebra::{UnitQuaternion, Vector3};

/// Controller settings.
#[derive(Clone, Debug)]
pub struct ControllerConfig {
    /// The MPC.
    pub mpc: MpcConfig,
    /// The gait.
    pub gait: Gait,
    /// The task.
    pub reference: Reference,
    /// Time between MPC solves, s.
    pub mpc_period_s: f64,
    /// Swing foot clearance, m.
    pub swing_height: f64,
    /// Raibert correction gain, s, and its clamp, m.
    pub raibert: (f64, f64),
}

impl ControllerConfig {
    /// Paper Table II's MPC and trot, foot clearance 0.10 m, MPC re-solved every 25 ms,
    /// Raibert gain 0.03 s clamped at 0.1 m (MIT Cheetah's).
    pub fn paper() -> ControllerConfig {
        ControllerConfig {
            mpc: MpcConfig::paper(),
            gait: Gait::trot(),
            reference: Reference::paper(),
            mpc_period_s: 0.025,
            swing_height: 0.10,
            raibert: (0.03, 0.1),
        }
    }
}

/// Gait + MPC + swing legs.
pub struct Controller {
    robot: Robot,
    cfg: ControllerConfig,
    mpc: Mpc,
    plan: Vec<[Vector3<f64>; 4]>,
    plan_t: f64,
    contacts: Option<[bool; 4]>,
    swing_from: [Vector3<f64>; 4],
}

impl Controller {
    /// A controller for `robot`.
    pub fn new(robot: Robot, cfg: ControllerConfig) -> Controller {
        let mpc = Mpc::new(robot.clone(), cfg.mpc.clone());
        Controller {
            robot,
            cfg,
            mpc,
            plan: Vec::new(),
            plan_t: f64::NEG_INFINITY,
            contacts: None,
            swing_from: [Vector3::zeros(); 4],
        }
    }

    /// The settings.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// One control step at time `t`: the body state, the feet (world positions) and the
    /// friction coefficient the MPC should assume. Returns each leg's command and, when the
    /// MPC was solved this step, its solution.
    pub fn update(
        &mut self,
        t: f64,
        body: &BodyState,
        feet: &[Vector3<f64>; 4],
        mu: f64,
    ) -> ([LegCommand; 4], Option<MpcSolution>) {
        let gait = &self.cfg.gait;
        let now = gait.contacts(t);
        for leg in 0..4 {
            let was_stance = self.contacts.map(|c| c[leg]).unwrap_or(true);
            if was_stance && !now[leg] {
                self.swing_from[leg] = feet[leg];
            }
        }
        let changed = self.contacts != Some(now);
        self.contacts = Some(now);
        let rot = UnitQuaternion::from_euler_angles(body.rpy.x, body.rpy.y, body.rpy.z);
        let (s, c) = body.rpy.z.sin_cos();
        let r = &self.cfg.reference;
        let vel_des = Vector3::new(c * r.vel_x - s * r.vel_y, s * r.vel_x + c * r.vel_y, 0.0);
        let foothold = |leg: usize, remaining: f64| {
            let shoulder = body.pos + rot * self.robot.shoulders[leg];
            raibert_foothold(
                shoulder,
                Vector3::new(body.vel.x, body.vel.y, 0.0),
                vel_des,
                remaining,
                gait.stance_s(),
                self.cfg.raibert.0,
                self.cfg.raibert.1,
            )
        };
        let mut solution = None;
        if changed || t - self.plan_t >= self.cfg.mpc_period_s - 1e-9 {
            let (h, dt) = (self.cfg.mpc.horizon, self.cfg.mpc.dt);
            let schedule = gait.schedule(t, h, dt);
            // Swing feet enter the model where they will land.
            let model_feet: [Vector3<f64>; 4] = std::array::from_fn(|leg| {
                if now[leg] {
                    feet[leg]
                } else {
                    foothold(leg, gait.phase(t, leg).remaining_s)
                }
            });
            let problem = MpcProblem {
                state: *body,
                feet: model_feet,
                contacts: &schedule,
                mu,
                reference: *r,
            };
            let sol = self.mpc.solve(&problem);
            self.plan = sol.forces.clone();
            self.plan_t = t;
            solution = Some(sol);
        }
        let k = (((t - self.plan_t) / self.cfg.mpc.dt).floor() as usize)
            .min(self.plan.len().saturating_sub(1));
        let cmds = std::array::from_fn(|leg| {
            let ph = gait.phase(t, leg);
            if ph.stance {
                LegCommand::Stance {
                    force: self.plan.get(k).map(|f| f[leg]).unwrap_or_default(),
                }
            } else {
                let to = foothold(leg, ph.remaining_s);
                let (pos, vel) = swing_path(
                    self.swing_from[leg],
                    to,
                    self.cfg.swing_height,
                    ph.progress,
                    gait.swing_s(),
                );
                LegCommand::Swing { pos, vel }
            }
        });
        (cmds, solution)
    }
}
