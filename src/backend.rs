//! The backend boundary shared by the network engine and the planner: which backend the
//! caller asked for ([`BackendChoice`]), which one runs ([`Backend`]), and the one rule
//! that turns the first into the second — written once here so the engine and the planner
//! behave alike:
//!
//! - `Cpu` never touches the GPU.
//! - `Gpu` opens the shared device (a software adapter such as lavapipe is accepted); no
//!   usable adapter, or a GPU object that cannot be built on it, is an [`Error::Gpu`].
//! - `Auto` takes a hardware adapter when one is usable ([`GpuContext::for_auto`]); when
//!   none is, or the GPU object cannot be built on it, it runs on the CPU and says why in a
//!   note. A failure *during* a run under `Auto` redoes that work on the CPU
//!   ([`runtime_fallback`]); after a lost device (or a hung one) it stays there.
//!
//! Both networks ([`crate::cpu::CpuNetwork`], [`crate::gpu::GpuNet`]) implement
//! [`Network`]: a batch in, [`Outputs`] out.
//!
//! Notes are returned to the caller (or handed to a note sink it installs); the library
//! does not print. Messages do not name command-line flags.

use crate::error::{Error, Result};
use crate::gpu::{FailureKind, GpuContext, GpuFailure};
use std::sync::Arc;

/// Which backend to use (the CLI's `--backend`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum BackendChoice {
    /// A hardware GPU when one is usable, else the CPU (and say why on stderr). Software
    /// adapters (lavapipe/llvmpipe, WARP) are declined, being slower than the CPU path, unless
    /// RSNET_AUTO_SOFTWARE_GPU=1.
    #[default]
    Auto,
    /// The multi-threaded CPU path.
    Cpu,
    /// The wgpu/WGSL path on any adapter, software ones included; an error when there is
    /// none.
    Gpu,
}

pub use crate::network::{Backend, Network, Outputs};

/// A callback that receives the notes a long-lived object produces while it runs (a batch
/// redone on the CPU, say). The CLI installs one that prints to stderr.
pub type NoteSink = Box<dyn FnMut(&str) + Send>;

/// The GPU context `choice` allows: the shared one for `Gpu`, one with a hardware adapter
/// for `Auto`, an error for `Cpu` (which never opens a device).
pub fn gpu_context(choice: BackendChoice) -> Result<Arc<GpuContext>> {
    match choice {
        BackendChoice::Cpu => Err(Error::Gpu(GpuFailure::new(
            FailureKind::Unavailable,
            "the CPU backend was chosen",
        ))),
        BackendChoice::Auto => GpuContext::for_auto(),
        BackendChoice::Gpu => GpuContext::shared(),
    }
}

/// What [`select`] decided.
pub struct Selected<T> {
    /// The GPU object, when the GPU runs; `None` means the CPU runs.
    pub gpu: Option<T>,
    /// Which adapter runs it, or why `Auto` chose the CPU.
    pub note: Option<String>,
}

/// The selection rule (module docs): given the choice, the context opening gave (or its
/// error), and how to build the GPU object on a context, returns the object (GPU) or none
/// (CPU) with a note; `what` names the object in messages ("the network", "the planner").
pub fn select<T>(
    choice: BackendChoice,
    ctx: Result<Arc<GpuContext>>,
    what: &str,
    build: impl FnOnce(Arc<GpuContext>) -> Result<T>,
) -> Result<Selected<T>> {
    let strip = |e: &Error| e.to_string().trim_start_matches("GPU: ").to_string();
    match choice {
        BackendChoice::Cpu => Ok(Selected {
            gpu: None,
            note: None,
        }),
        BackendChoice::Gpu => {
            let ctx = ctx.map_err(|e| {
                Error::Gpu(GpuFailure::new(
                    e.gpu_kind().unwrap_or(FailureKind::Unavailable),
                    format!("the GPU backend was requested, but {}", strip(&e)),
                ))
            })?;
            let name = ctx.describe();
            let obj = build(ctx).map_err(|e| {
                Error::Gpu(GpuFailure::new(
                    e.gpu_kind().unwrap_or(FailureKind::Other),
                    format!("cannot run {what} on {name}: {}", strip(&e)),
                ))
            })?;
            Ok(Selected {
                gpu: Some(obj),
                note: Some(format!("on {name}")),
            })
        }
        BackendChoice::Auto => match ctx {
            Err(e) => Ok(Selected {
                gpu: None,
                note: Some(format!("GPU: none usable — {}", short_reason(&strip(&e)))),
            }),
            Ok(ctx) => {
                let name = ctx.describe();
                match build(ctx) {
                    Ok(obj) => Ok(Selected {
                        gpu: Some(obj),
                        note: Some(format!("on {name}")),
                    }),
                    // Bad input is the caller's to fix on any backend: no fallback.
                    Err(e @ (Error::Planner(_) | Error::Input(_))) => Err(e),
                    Err(e) => Ok(Selected {
                        gpu: None,
                        note: Some(format!(
                            "GPU {name} cannot run {what} ({}); using the CPU",
                            strip(&e)
                        )),
                    }),
                }
            }
        },
    }
}

/// The head of a reason, up to its first details ("no GPU adapter found (…); install …" →
/// "no GPU adapter found"): `Auto`'s note is printed once per run, so it stays one short
/// line; `--backend gpu` reports the whole reason as its error.
fn short_reason(reason: &str) -> &str {
    let end = [" (", "; "]
        .iter()
        .filter_map(|sep| reason.find(sep))
        .min()
        .unwrap_or(reason.len());
    &reason[..end]
}

/// What `Auto` does after a GPU failure during a run.
pub struct Fallback {
    /// The note for the caller ("… redone on the CPU").
    pub note: String,
    /// Whether the GPU object is to be dropped for good (device lost or hung).
    pub abandon_gpu: bool,
}

/// Under `Auto`, how to react to `failure` while running one `unit` of work ("batch",
/// "cycle") on the GPU: redo it on the CPU and, when the device is lost or hung — or the
/// GPU object keeps state on the device that the failure may have torn (`stateful`) — stay
/// there. `None` under `Gpu` (the failure is the caller's error) and `Cpu`.
pub fn runtime_fallback(
    choice: BackendChoice,
    failure: &GpuFailure,
    unit: &str,
    stateful: bool,
) -> Option<Fallback> {
    if choice != BackendChoice::Auto {
        return None;
    }
    let abandon_gpu =
        stateful || matches!(failure.kind, FailureKind::DeviceLost | FailureKind::Timeout);
    let note = if abandon_gpu {
        format!("GPU failed ({failure}); this {unit} and later ones run on the CPU")
    } else {
        format!("GPU failed ({failure}); this {unit} was redone on the CPU")
    };
    Some(Fallback { note, abandon_gpu })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_adapter() -> Result<Arc<GpuContext>> {
        Err(Error::Gpu(GpuFailure::new(
            FailureKind::Unavailable,
            "no GPU adapter found (test)",
        )))
    }

    #[test]
    fn auto_without_an_adapter_selects_the_cpu_with_a_note() {
        let s = select(BackendChoice::Auto, no_adapter(), "x", |_| Ok(1)).unwrap();
        assert!(s.gpu.is_none());
        let note = s.note.unwrap();
        assert_eq!(note, "GPU: none usable — no GPU adapter found");
        assert!(!note.contains("--"), "names a flag: {note}");
    }

    #[test]
    fn the_auto_note_keeps_the_head_of_the_reason() {
        assert_eq!(
            short_reason("no GPU adapter found (NotFound); install a driver"),
            "no GPU adapter found"
        );
        assert_eq!(
            short_reason("llvmpipe is software (a CPU-emulated driver: slower)"),
            "llvmpipe is software"
        );
        assert_eq!(short_reason("device lost"), "device lost");
    }

    #[test]
    fn gpu_without_an_adapter_is_an_unavailable_error() {
        let e = select(BackendChoice::Gpu, no_adapter(), "x", |_| Ok(1))
            .err()
            .unwrap();
        assert_eq!(e.gpu_kind(), Some(FailureKind::Unavailable));
        let m = e.to_string();
        assert!(
            m.contains("GPU backend was requested, but no GPU adapter"),
            "{m}"
        );
        assert!(!m.contains("--"), "names a flag: {m}");
    }

    #[test]
    fn cpu_never_builds() {
        let s = select::<u8>(BackendChoice::Cpu, no_adapter(), "x", |_| panic!("built")).unwrap();
        assert!(s.gpu.is_none() && s.note.is_none());
    }

    #[test]
    fn runtime_fallback_only_under_auto_and_abandons_a_lost_device() {
        let lost = GpuFailure::new(FailureKind::DeviceLost, "gone");
        let oom = GpuFailure::new(FailureKind::OutOfMemory, "full");
        assert!(runtime_fallback(BackendChoice::Gpu, &lost, "batch", false).is_none());
        assert!(runtime_fallback(BackendChoice::Cpu, &lost, "batch", false).is_none());
        let f = runtime_fallback(BackendChoice::Auto, &lost, "batch", false).unwrap();
        assert!(f.abandon_gpu && f.note.contains("this batch and later ones run on the CPU"));
        let f = runtime_fallback(BackendChoice::Auto, &oom, "batch", false).unwrap();
        assert!(!f.abandon_gpu && f.note.contains("batch was redone on the CPU"));
        let f = runtime_fallback(BackendChoice::Auto, &oom, "cycle", true).unwrap();
        assert!(f.abandon_gpu && f.note.contains("this cycle and later ones"));
    }
}
