//! The legged half of the paper: a quadruped whose convex MPC takes its friction cone from
//! the network's μ̂, walked in a rigid-body simulator with Coulomb contact.
//!
//! - [`model`]: the Go1-sized robot and the MPC's state layout and weights;
//! - [`mpc`]: the condensed friction-cone QP (Clarabel) — the call a real control loop makes;
//! - [`gait`]: trot schedule, Raibert footholds, swing paths;
//! - [`controller`]: gait + MPC + swing legs, one update per control step;
//! - [`sim`]: the simulator (floating body, point feet, spring–damper Coulomb ground);
//! - [`episode`]: one simulated episode and its metrics;
//! - [`montecarlo`]: paper Table III — fixed μ vs the network's μ̂ vs the true μ;
//! - [`plot`]: the pictures (paper Fig. 7 style).
//!
//! A control loop that has its own state estimate and contact schedule calls [`mpc::Mpc`]:
//!
//! ```
//! use rsnet::quadruped::{model::{BodyState, Robot}, mpc::{Mpc, MpcConfig, MpcProblem, Reference}};
//! use nalgebra::Vector3;
//! let robot = Robot::go1();
//! let mut mpc = Mpc::new(robot.clone(), MpcConfig::paper());
//! let state = BodyState { rpy: Vector3::zeros(), pos: Vector3::new(0.0, 0.0, 0.32),
//!                         omega: Vector3::zeros(), vel: Vector3::zeros() };
//! let feet = robot.stance_feet_body().map(|f| f + state.pos);
//! let contacts = [[true, false, false, true]; 10]; // FR + RL in stance over the horizon
//! let sol = mpc.solve(&MpcProblem { state, feet, contacts: &contacts, mu: 0.3,
//!                                   reference: Reference::paper() });
//! assert!(!sol.fallback);
//! let f = sol.forces[0][0]; // force the ground should push the FR foot's body with, N
//! assert!(f.xy().norm() <= 0.3 * f.z + 1e-6);
//! ```

pub mod controller;
pub mod episode;
pub mod gait;
pub mod model;
pub mod montecarlo;
pub mod mpc;
#[cfg(feature = "cli")]
pub mod plot;
pub mod sim;
