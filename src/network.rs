//! What a network is to the rest of the crate, whichever backend runs it: a batch of
//! normalised patches in, [`Outputs`] out ([`Network`]), and which [`Backend`] that is. A
//! leaf: the CPU path implements it without the GPU runtime; the backend-selection rule is
//! [`crate::backend`]'s.

use crate::error::Result;

/// The backend a network or planner runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Multi-threaded CPU kernels.
    Cpu,
    /// wgpu/WGSL kernels.
    Gpu,
}

impl Backend {
    /// "cpu" or "gpu", as the JSON outputs spell it.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
        }
    }
}

/// Outputs of a batch, whichever backend computed them.
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    /// Patches in the batch.
    pub batch: usize,
    /// `batch × 1550` spectra.
    pub spectrum: Vec<f32>,
    /// `batch × K` terrain probabilities (softmax), when the weights have a terrain head.
    pub terrain_probs: Option<Vec<f32>>,
    /// `batch` friction coefficients, when the weights have a friction head.
    pub friction: Option<Vec<f32>>,
    /// `batch × XF_STATS` texture statistics of x_f (per-channel mean, then std).
    pub xf_stats: Vec<f32>,
}

/// A network on one backend: a batch of normalised NCHW patches (`batch × 3 × s × s`) in,
/// its outputs out. The engine checks the input; implementations may assume it is right.
pub trait Network: Send {
    /// Runs a batch. A GPU failure is an [`crate::Error::Gpu`] with its kind.
    fn forward(&mut self, input: &[f32], batch: usize) -> Result<Outputs>;
    /// Which backend this is.
    fn backend(&self) -> Backend;
}
