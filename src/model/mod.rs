//! The RS-Net graph: shapes and constants ([`config`]), parameters in PyTorch layout
//! ([`params`]), and the folded form both backends pack from ([`fold`]).

pub mod config;
pub mod fold;
pub mod params;

pub use config::Shapes;
pub use params::{HeadSpec, Params};
