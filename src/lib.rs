//! # rsnet — the RS-Net engine
//!
//! From RGB terrain patches, RS-Net predicts 1550-band spectral signatures, and from those
//! terrain classes and friction coefficients; the planner turns terrain into a cost map and
//! plans over it with Smooth MPPI. See the README for the CLI and `examples/` for the library.
//!
//! Layout: [`model`] (graph, shapes, parameters) · [`weights`] (file readers and writers) ·
//! [`cpu`] (the CPU kernels, also the test oracle) · [`gpu`] (wgpu device and WGSL backend) ·
//! [`engine`] (the API robot code calls) · [`dataset`] / [`eval`] / [`finetune`] (datasets on disk, the paper's figures, head fine-tuning) · [`perception`] (segments → terrain maps → ground grid) · [`planner`] (cost maps and MPPI) · [`cli`].
#![warn(missing_docs)]

pub mod cli;
pub mod cpu;
pub mod dataset;
pub mod engine;
pub mod error;
pub mod eval;
pub mod finetune;
pub mod gpu;
pub mod io;
pub mod model;
pub mod ood;
pub mod perception;
pub mod planner;
pub mod plot;
pub mod preprocess;
pub mod rng;
pub mod weights;

pub use error::{Error, Result};
