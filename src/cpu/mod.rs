//! The CPU path: multi-threaded kernels (AVX-512 when present, portable otherwise), in f32
//! or, on request, bf16 with f32 accumulation (AMX tiles or AVX-512 BF16).
//! It is the fallback when no GPU is usable and the oracle the GPU path is tested against.

pub mod gemm;
pub mod gemm_amx;
pub mod gemm_bf16;
pub mod net;
pub mod precision;
pub mod profile;

pub use net::{CpuNet, Outputs, Taps, Workspace};
pub use precision::{Bf16Kernel, Precision};
