//! Which number format the CPU network computes in, and which bf16 kernel runs it.
//!
//! f32 is the default and the reference. bf16 keeps the weights in bf16 (packed once at
//! load), rounds each layer's input activations to bf16 (round-to-nearest-even) once —
//! while making its GEMM rows, or, for the dense layers' bottleneck, in the epilogue of the
//! conv that writes it — accumulates in f32 and runs the bias, BatchNorm and ReLU epilogues
//! in f32. Rounding a layer's inputs and weights to 8 mantissa bits costs about 1e-3 relative
//! error; the layers whose roundings reach the spectrum undiluted (the transition, the last
//! dense layer, the reduce convs, fc1, fc2) keep f32 accuracy, so that the spectrum stays
//! within 1e-2 × its largest value (see `CpuNet::use_bf16`).

use crate::error::{Error, Result};

/// The CPU network's arithmetic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Precision {
    /// f32 everywhere (the reference).
    #[default]
    F32,
    /// bf16 multiplies, f32 accumulation and epilogues; an error where the CPU has neither
    /// AMX nor AVX-512 BF16.
    Bf16,
}

impl Precision {
    /// "f32" or "bf16", as the CLI and the JSON outputs spell it.
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }
}

/// The bf16 GEMM strategy. [`Bf16Kernel::detect`] picks, among those this CPU runs, the
/// one `RSNET_BF16_KERNEL` (`amx`, `avx512bf16`) names, else the fastest by timing
/// (`super::autotune`); both compute the same products with f32 accumulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bf16Kernel {
    /// AMX tiles ([`super::gemm_amx`]): one `tdpbf16ps` is a 16×16×32 multiply-accumulate.
    /// Needs CPUID amx-tile and amx-bf16, AVX-512 BF16 (for the conversions) and, on Linux,
    /// the kernel's permission for the tile state.
    Amx,
    /// AVX-512 BF16 `vdpbf16ps` ([`super::gemm_bf16`]): 32 multiply-accumulates per
    /// instruction, a 14×32 register tile like the f32 kernel's.
    Avx512Bf16,
}

impl Bf16Kernel {
    /// The kernel bf16 runs on here, or None where none runs: see [`Bf16Kernel::choice`].
    pub fn detect() -> Option<Bf16Kernel> {
        Bf16Kernel::choice().map(|(k, _)| *k)
    }

    /// The bf16 kernel and how it was chosen, made once per process: `RSNET_BF16_KERNEL`
    /// when it names one that runs here, else the only one that runs, else the faster of
    /// the two timed on the network's dense-layer GEMMs for a few milliseconds.
    pub fn choice() -> Option<&'static (Bf16Kernel, super::autotune::Choice)> {
        use std::sync::OnceLock;
        static CHOICE: OnceLock<Option<(Bf16Kernel, super::autotune::Choice)>> = OnceLock::new();
        CHOICE
            .get_or_init(|| {
                let cands: Vec<Bf16Kernel> = [Bf16Kernel::Amx, Bf16Kernel::Avx512Bf16]
                    .into_iter()
                    .filter(|k| k.available())
                    .collect();
                if cands.is_empty() {
                    return None;
                }
                let forced = super::autotune::env_override("RSNET_BF16_KERNEL");
                let how = super::gemm::tune_bf16(&cands, forced.as_deref());
                Some((cands[how.index], how))
            })
            .as_ref()
    }

    /// Whether this kernel runs here.
    pub fn available(self) -> bool {
        match self {
            Bf16Kernel::Amx => super::gemm_amx::amx_usable() && has_avx512_bf16(),
            Bf16Kernel::Avx512Bf16 => has_avx512_bf16(),
        }
    }

    /// "amx" or "avx512bf16".
    pub fn name(self) -> &'static str {
        match self {
            Bf16Kernel::Amx => "amx",
            Bf16Kernel::Avx512Bf16 => "avx512bf16",
        }
    }

    /// The kernel for `precision` (None for f32), or why bf16 cannot run here.
    pub fn for_precision(precision: Precision) -> Result<Option<Bf16Kernel>> {
        match precision {
            Precision::F32 => Ok(None),
            Precision::Bf16 => Bf16Kernel::detect().map(Some).ok_or_else(|| {
                Error::Input(
                    "--precision bf16 needs a CPU with AMX or AVX-512 BF16, and this one has \
                     neither; use --precision f32"
                        .into(),
                )
            }),
        }
    }
}

/// AVX-512 F/BW/VL and BF16: what the bf16 packing and the `vdpbf16ps` kernel use.
pub fn has_avx512_bf16() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512bf16")
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}
