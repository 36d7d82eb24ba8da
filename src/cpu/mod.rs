//! The CPU path: multi-threaded f32 kernels (AVX-512, AVX2 + FMA or portable, the fastest
//! of those the CPU runs chosen by timing them: [`autotune`]).
//! It is the fallback when no GPU is usable and the oracle the GPU path is tested against.

pub mod autotune;
pub mod gemm;
pub mod gemm_amx;
pub mod gemm_bf16;
pub mod net;
pub mod precision;
pub mod profile;

/// The outputs type lives at the backend boundary; re-exported where it used to be.
pub use crate::network::Outputs;
pub use net::{CpuNet, CpuNetwork, Taps, Workspace};
pub use precision::{Bf16Kernel, Precision};
