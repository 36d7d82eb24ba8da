//! A rigid-body simulator with four point feet and compliant Coulomb ground contact.
//!
//! The body is one rigid body (the MPC's 12 kg, with its inertia); each lower leg is a point
//! mass at its foot, joined to the body by a massless leg that transmits a force:
//! - a stance leg pushes with the controller's force f (the body gets f, the foot −f) plus
//!   a damping `kd_stance` on the foot's world velocity, as a torque-controlled leg does;
//! - a swing leg tracks its swing path with a Cartesian PD (and carries the foot's weight);
//! - a leg stretched past its reach meets a stiff end stop and can no longer push.
//!
//! Ground (the plane z = 0): normal force √δ·(K·δ + D·δ̇) on a penetration δ (never
//! pulling); tangential force from a stick spring anchored where the foot touched down,
//! √δ·(−K·d − D·ḋ), projected onto μ_true·f_n when it would exceed it (the anchor slides with
//! the foot: the foot slips and the body gets only what friction allows). The projection is
//! onto the disc (`Cone`) or per axis (`Box`, PyBullet's default).
//!
//! Integration: semi-implicit Euler in `substeps` per step; the body's rotation integrates
//! its world angular momentum (so without torques it is conserved exactly) and the
//! orientation with the exponential map. Everything is deterministic.

use super::model::{BodyState, Robot};
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};

/// How the tangential force is limited.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FrictionModel {
    /// ‖f_t‖ ≤ μ f_n.
    #[default]
    Cone,
    /// |f_x|, |f_y| ≤ μ f_n each.
    Box,
}

/// Simulator parameters.
#[derive(Clone, Debug)]
pub struct SimParams {
    /// Control step, s (leg commands are held for one step).
    pub dt: f64,
    /// Integration substeps per control step.
    pub substeps: usize,
    /// Gravity, m/s² (0 for the momentum test).
    pub gravity: f64,
    /// Contact stiffness K, N/m^1.5.
    pub contact_k: f64,
    /// Contact damping D, N·s/m^1.5.
    pub contact_d: f64,
    /// The ground's true friction coefficient.
    pub mu_true: f64,
    /// Disc or box friction.
    pub friction: FrictionModel,
    /// Damping of a stance leg on its foot's velocity, N·s/m.
    pub kd_stance: f64,
    /// Swing PD stiffness per axis, N/m.
    pub kp_swing: Vector3<f64>,
    /// Swing PD damping, N·s/m.
    pub kd_swing: f64,
    /// End stop of an over-stretched leg: stiffness N/m and damping N·s/m.
    pub reach_stop: (f64, f64),
}

impl SimParams {
    /// 1 ms steps of 4 substeps; the contact figures of MIT's Cheetah simulator
    /// (K = 5e5, D = 5e3); its swing PD (Kp diag(700, 700, 150), Kd 7).
    pub fn new(mu_true: f64) -> SimParams {
        SimParams {
            dt: 0.001,
            substeps: 4,
            gravity: super::model::GRAVITY,
            contact_k: 5e5,
            contact_d: 5e3,
            mu_true,
            friction: FrictionModel::Cone,
            kd_stance: 7.0,
            kp_swing: Vector3::new(700.0, 700.0, 150.0),
            kd_swing: 7.0,
            reach_stop: (5000.0, 50.0),
        }
    }
}

/// What a leg does during one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LegCommand {
    /// Push: `force` is the ground reaction wanted on the body (world frame, N).
    Stance {
        /// Force on the body, N.
        force: Vector3<f64>,
    },
    /// Follow a swing path point (world frame).
    Swing {
        /// Desired foot position, m.
        pos: Vector3<f64>,
        /// Desired foot velocity, m/s.
        vel: Vector3<f64>,
    },
    /// No force (the foot hangs free).
    Limp,
}

/// The floating body.
#[derive(Clone, Debug)]
pub struct Body {
    /// CoM position, m.
    pub pos: Vector3<f64>,
    /// CoM velocity, m/s.
    pub vel: Vector3<f64>,
    /// Orientation (body to world).
    pub rot: UnitQuaternion<f64>,
    /// Angular momentum about the CoM, world frame, kg·m²/s.
    pub ang_mom: Vector3<f64>,
}

/// One foot.
#[derive(Clone, Debug)]
pub struct Foot {
    /// Position, m.
    pub pos: Vector3<f64>,
    /// Velocity, m/s.
    pub vel: Vector3<f64>,
    /// Where the tangential spring is anchored while in contact.
    anchor: Option<Vector2<f64>>,
    /// Ground force on the foot, averaged over the last step, N.
    pub ground_force: Vector3<f64>,
    /// Whether friction limited the tangential force during the last step.
    pub slipped: bool,
}

/// The simulated robot and ground.
#[derive(Clone, Debug)]
pub struct Sim {
    robot: Robot,
    params: SimParams,
    /// The body.
    pub body: Body,
    /// The feet, in leg order.
    pub feet: [Foot; 4],
    /// Simulated time, s.
    pub t: f64,
    inertia_inv: Matrix3<f64>,
}

impl Sim {
    /// The robot standing still: CoM at `height`, feet on the ground under the shoulders,
    /// each pre-loaded with a quarter of the weight (so nothing drops at the start).
    pub fn standing(robot: Robot, params: SimParams, height: f64) -> Sim {
        let body = Body {
            pos: Vector3::new(0.0, 0.0, height),
            vel: Vector3::zeros(),
            rot: UnitQuaternion::identity(),
            ang_mom: Vector3::zeros(),
        };
        let w = (robot.mass / 4.0 + robot.foot_mass) * params.gravity;
        // Penetration that carries w: w = K δ^1.5.
        let delta = if params.gravity > 0.0 {
            (w / params.contact_k).powf(2.0 / 3.0)
        } else {
            0.0
        };
        let feet = robot.shoulders.map(|s| Foot {
            pos: Vector3::new(s.x, s.y, -delta),
            vel: Vector3::zeros(),
            anchor: Some(Vector2::new(s.x, s.y)),
            ground_force: Vector3::new(0.0, 0.0, w),
            slipped: false,
        });
        let inertia_inv = robot
            .inertia
            .try_inverse()
            .unwrap_or_else(Matrix3::identity);
        Sim {
            robot,
            params,
            body,
            feet,
            t: 0.0,
            inertia_inv,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// The robot.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// World angular velocity, rad/s.
    pub fn omega(&self) -> Vector3<f64> {
        let r = self.body.rot.to_rotation_matrix();
        let iw_inv = r.matrix() * self.inertia_inv * r.matrix().transpose();
        iw_inv * self.body.ang_mom
    }

    /// The body state as a controller sees it.
    pub fn body_state(&self) -> BodyState {
        let (r, p, y) = self.body.rot.euler_angles();
        BodyState {
            rpy: Vector3::new(r, p, y),
            pos: self.body.pos,
            omega: self.omega(),
            vel: self.body.vel,
        }
    }

    /// Foot positions, m.
    pub fn foot_positions(&self) -> [Vector3<f64>; 4] {
        std::array::from_fn(|l| self.feet[l].pos)
    }

    /// Shoulder `leg` in the world frame.
    pub fn shoulder(&self, leg: usize) -> Vector3<f64> {
        self.body.pos + self.body.rot * self.robot.shoulders[leg]
    }

    /// Linear momentum of body and feet, and angular momentum about the world origin.
    pub fn momentum(&self) -> (Vector3<f64>, Vector3<f64>) {
        let (m, mf) = (self.robot.mass, self.robot.foot_mass);
        let mut p = self.body.vel * m;
        let mut l = self.body.ang_mom + self.body.pos.cross(&(self.body.vel * m));
        for f in &self.feet {
            p += f.vel * mf;
            l += f.pos.cross(&(f.vel * mf));
        }
        (p, l)
    }

    /// Advances one control step with the legs doing `cmds`.
    pub fn step(&mut self, cmds: &[LegCommand; 4]) {
        let n = self.params.substeps.max(1);
        let h = self.params.dt / n as f64;
        let mut ground_sum = [Vector3::zeros(); 4];
        let mut slipped = [false; 4];
        for _ in 0..n {
            let omega = self.omega();
            let mut f_body = Vector3::zeros();
            let mut tau = Vector3::zeros();
            for leg in 0..4 {
                let f_on_body = self.leg_force(leg, &cmds[leg], omega);
                let (g, slip) = self.ground_force(leg);
                ground_sum[leg] += g;
                slipped[leg] |= slip;
                tau += (self.feet[leg].pos - self.body.pos).cross(&f_on_body);
                let foot = &mut self.feet[leg];
                let acc = (g - f_on_body) / self.robot.foot_mass
                    - Vector3::new(0.0, 0.0, self.params.gravity);
                foot.vel += acc * h;
                foot.pos += foot.vel * h;
                f_body += f_on_body;
            }
            let b = &mut self.body;
            b.vel += (f_body / self.robot.mass - Vector3::new(0.0, 0.0, self.params.gravity)) * h;
            b.pos += b.vel * h;
            b.ang_mom += tau * h;
            let r = b.rot.to_rotation_matrix();
            let w = r.matrix() * self.inertia_inv * r.matrix().transpose() * b.ang_mom;
            b.rot = UnitQuaternion::from_scaled_axis(w * h) * b.rot;
        }
        for leg in 0..4 {
            self.feet[leg].ground_force = ground_sum[leg] / n as f64;
            self.feet[leg].slipped = slipped[leg];
        }
        self.t += self.params.dt;
    }

    /// The force leg `leg` puts on the body (the foot gets its opposite).
    fn leg_force(&self, leg: usize, cmd: &LegCommand, omega: Vector3<f64>) -> Vector3<f64> {
        let foot = &self.feet[leg];
        let arm = self.body.rot * self.robot.shoulders[leg];
        let shoulder = self.body.pos + arm;
        let d = foot.pos - shoulder;
        let len = d.norm();
        let over = len - self.robot.leg_reach;
        let mut f = match cmd {
            // A stretched leg is singular: it cannot push along the ground any more.
            LegCommand::Stance { force } if over <= 0.0 => force + foot.vel * self.params.kd_stance,
            LegCommand::Stance { .. } | LegCommand::Limp => Vector3::zeros(),
            LegCommand::Swing { pos, vel } => {
                let on_foot = self.params.kp_swing.component_mul(&(pos - foot.pos))
                    + (vel - foot.vel) * self.params.kd_swing
                    + Vector3::new(0.0, 0.0, self.robot.foot_mass * self.params.gravity);
                -on_foot
            }
        };
        if over > 0.0 {
            let dir = d / len;
            let rel_v = foot.vel - (self.body.vel + omega.cross(&arm));
            let (k, c) = self.params.reach_stop;
            // The stop pulls the foot back towards the shoulder (and the body towards the foot).
            let pull = k * over + c * rel_v.dot(&dir);
            f += dir * pull.max(0.0);
        }
        f
    }

    /// Ground force on foot `leg` (and whether friction limited it); updates the anchor.
    fn ground_force(&mut self, leg: usize) -> (Vector3<f64>, bool) {
        let (k, d) = (self.params.contact_k, self.params.contact_d);
        let mu = self.params.mu_true;
        let model = self.params.friction;
        let foot = &mut self.feet[leg];
        let depth = -foot.pos.z;
        if depth <= 0.0 {
            foot.anchor = None;
            return (Vector3::zeros(), false);
        }
        let sq = depth.sqrt();
        let fn_ = (sq * (k * depth - d * foot.vel.z)).max(0.0);
        let p = foot.pos.xy();
        let v = foot.vel.xy();
        let anchor = *foot.anchor.get_or_insert(p);
        let mut ft = -(p - anchor) * (sq * k) - v * (sq * d);
        let limit = mu * fn_;
        let mut slipped = false;
        match model {
            FrictionModel::Cone => {
                let n = ft.norm();
                if n > limit {
                    ft *= limit / n;
                    slipped = true;
                }
            }
            FrictionModel::Box => {
                for i in 0..2 {
                    if ft[i].abs() > limit {
                        ft[i] = ft[i].signum() * limit;
                        slipped = true;
                    }
                }
            }
        }
        if slipped {
            // Move the anchor so that the spring alone gives the limited force: the foot
            // has slid and sticks again wherever it stops.
            let defl = -(ft / sq + v * d) / k;
            foot.anchor = Some(p - defl);
        }
        (Vector3::new(ft.x, ft.y, fn_), slipped)
    }
}
