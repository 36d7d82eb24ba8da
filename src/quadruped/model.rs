//! The robot: a Unitree Go1-sized body, its legs and the MPC's single-rigid-body model.
//!
//! Figures (sources, read and restated in `docs/quadruped.md`):
//! - Go1 URDF (`unitree_ros`, `go1_description/urdf/go1.urdf`): total mass 13.1 kg, hip
//!   joints at (±0.1881, ±0.04675, 0) m, thigh joint 0.08 m further out, thigh and calf
//!   0.213 m each, standing feet at (±0.1881, ±0.13, −0.32) m from the trunk's centre.
//! - The paper authors' LMPC (`RIVeR-Lab/Chance-Constrained-MPC`): controller model
//!   m = 12.0 kg, I = diag(0.081, 0.268, 0.302) kg·m².
//! - Leg indices follow Unitree's order: 0 FR, 1 FL, 2 RR, 3 RL.

use nalgebra::{Matrix3, Vector3};

/// Leg names in index order (Unitree's: front-right, front-left, rear-right, rear-left).
pub const LEG_NAMES: [&str; 4] = ["FR", "FL", "RR", "RL"];

/// Gravity, m/s².
pub const GRAVITY: f64 = 9.81;

/// The robot's physical description, shared by the MPC model and the simulator.
#[derive(Clone, Debug)]
pub struct Robot {
    /// Body (trunk plus thighs) mass in kg: what the MPC's single rigid body weighs.
    pub mass: f64,
    /// Body inertia about the CoM in the body frame, kg·m².
    pub inertia: Matrix3<f64>,
    /// Shoulders (thigh joints) in the body frame, m: where a leg's reach is measured from
    /// and where the Raibert foothold is placed under.
    pub shoulders: [Vector3<f64>; 4],
    /// Largest hip-to-foot distance, m (thigh + calf, fully stretched).
    pub leg_reach: f64,
    /// Mass of each lower leg and foot in kg, simulated as a point at the foot (the MPC
    /// ignores it, as convex MPCs do).
    pub foot_mass: f64,
    /// Standing CoM height, m.
    pub stand_height: f64,
    /// Largest normal force one foot may be asked for, N.
    pub f_max: f64,
}

impl Robot {
    /// The Go1 figures above. The lower legs (0.2 kg each, an assumption close to the URDF's
    /// calf + foot) are simulated as foot point masses on top of the 12 kg body.
    pub fn go1() -> Robot {
        let (x, y) = (0.1881, 0.04675 + 0.08);
        Robot {
            mass: 12.0,
            inertia: Matrix3::from_diagonal(&Vector3::new(0.081, 0.268, 0.302)),
            shoulders: [
                Vector3::new(x, -y, 0.0),
                Vector3::new(x, y, 0.0),
                Vector3::new(-x, -y, 0.0),
                Vector3::new(-x, y, 0.0),
            ],
            leg_reach: 0.213 * 2.0,
            foot_mass: 0.2,
            stand_height: 0.32,
            // Assumption: about 1.25 body weights on one foot, well inside what a Go1's knee
            // gives at standing posture; the authors' 10·m·g never binds.
            f_max: 150.0,
        }
    }

    /// Foot positions of the standing pose in the body frame (under the shoulders).
    pub fn stance_feet_body(&self) -> [Vector3<f64>; 4] {
        self.shoulders
            .map(|s| Vector3::new(s.x, s.y, -self.stand_height))
    }
}

/// The body's state as the MPC sees it (world frame; Z-Y-X Euler angles).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// Roll, pitch, yaw in rad (R = Rz(yaw)·Ry(pitch)·Rx(roll)).
    pub rpy: Vector3<f64>,
    /// CoM position, m.
    pub pos: Vector3<f64>,
    /// Angular velocity in the world frame, rad/s.
    pub omega: Vector3<f64>,
    /// CoM velocity, m/s.
    pub vel: Vector3<f64>,
}

impl BodyState {
    /// The 13-vector [rpy, p, ω, v, g] of the linear model.
    pub fn to_x(&self, g: f64) -> [f64; 13] {
        let mut x = [0.0; 13];
        for i in 0..3 {
            x[i] = self.rpy[i];
            x[3 + i] = self.pos[i];
            x[6 + i] = self.omega[i];
            x[9 + i] = self.vel[i];
        }
        x[12] = g;
        x
    }
}

/// Names of the 13 MPC states, in order.
pub const STATE_NAMES: [&str; 13] = [
    "roll", "pitch", "yaw", "x", "y", "z", "wx", "wy", "wz", "vx", "vy", "vz", "g",
];

/// Weights on the 13 states (paper Table II): z 50; vx, vy 10, 5; ωx, ωy, ωz 0.2, 0.2, 1.0;
/// roll, pitch 0.2; nothing on yaw, x, y (the task is a velocity, not a place) or g.
pub fn paper_state_weights() -> [f64; 13] {
    [
        0.2, 0.2, 0.0, 0.0, 0.0, 50.0, 0.2, 0.2, 1.0, 10.0, 5.0, 0.0, 0.0,
    ]
}

/// Weight on every force component (paper Table II).
pub const PAPER_FORCE_WEIGHT: f64 = 1e-6;
