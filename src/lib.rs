//! # rsnet — the RS-Net engine
//!
//! From RGB terrain patches, RS-Net predicts 1550-band spectral signatures, and from those
//! terrain classes and friction coefficients; the planner turns terrain into a cost map and
//! plans over it with Smooth MPPI. See the README for the CLI and `examples/` for the library.
//!
//! Layout: [`model`] (graph, shapes, parameters) · [`weights`] (file readers and writers) ·
//! [`network`] (the [`Network`] trait and its [`Outputs`]; a leaf) · [`failure`] (classified
//! GPU failures; a leaf) · [`backend`] (the backend choice and its one selection/fallback
//! rule) · [`cpu`] (the CPU kernels, also the test oracle) · [`gpu`] (the GPU runtime, open
//! to any consumer that declares its kernels, and the WGSL network backend) · [`engine`]
//! (the API robot code calls) · [`record`] (one result as `infer` reports it) · [`dataset`] /
//! [`eval`] / [`finetune`] (datasets on disk, the paper's figures, head fine-tuning) ·
//! [`perception`] (segments → terrain maps → ground grid; [`perception::session`] owns a
//! mapping run) · [`planner`] (cost maps and MPPI) · [`gpu_loop`] (the GPU robot loop) ·
//! [`quadruped`] (friction-cone MPC, simulator, Monte Carlo) · [`ros`] (ROS 2 bags in and
//! out, whole-bag runs, the node) · `cli` (the command-line tool: parsing and printing only).
//!
//! Robot code needs only the re-exports below: [`Engine`] and its [`BatchOutputs`], the
//! weights, and [`new_planner`] with [`Planner`], [`Plan`], [`PlannerConfig`], [`CostMap`],
//! [`State`], [`Control`].
//!
//! Features: `cli` (default) builds the `rsnet` tool and its pictures (clap, indicatif,
//! plotters); a robot embedding the library uses `default-features = false` and builds none
//! of them.
#![warn(missing_docs)]

pub mod backend;
#[cfg(feature = "cli")]
pub mod cli;
pub mod cpu;
pub mod dataset;
pub mod engine;
pub mod error;
pub mod eval;
pub mod failure;
pub mod finetune;
pub mod friction_bound;
pub mod gpu;
pub mod gpu_loop;
pub mod io;
pub mod model;
pub mod network;
pub mod ood;
pub mod perception;
pub mod planner;
#[cfg(feature = "cli")]
pub mod plot;
pub mod preprocess;
pub mod quadruped;
pub mod record;
pub mod rng;
pub mod ros;
pub mod spectrum;
pub mod weights;

#[cfg(test)]
mod kernel_registry_tests;

pub use backend::{Backend, BackendChoice, Network, Outputs};
pub use engine::{BatchOutputs, Engine};
pub use error::{Error, Result};
pub use gpu_loop::{LoopOptions, RobotLoop};
pub use planner::{new_planner, Control, CostMap, Plan, Planner, PlannerConfig, State};
pub use preprocess::Rgb8;
pub use weights::Weights;
