//! The API robot code calls: load weights once, then run batches of RGB patches (images or
//! raw normalised tensors) to spectra, terrain classes and friction. Buffers and packed
//! weights are kept inside the [`Engine`] and reused across calls.
//!
//! ```no_run
//! use rsnet::engine::{Engine, BackendChoice};
//! let weights = rsnet::weights::load_default()?;
//! let mut engine = Engine::new(weights, BackendChoice::Auto)?;
//! let patch = rsnet::preprocess::load_image("patch.png".as_ref())?;
//! let out = engine.run_images(&[patch])?;
//! println!("{} bands, friction {:?}", out.spectrum(0).len(), out.friction(0));
//! # Ok::<(), rsnet::Error>(())
//! ```

use crate::backend::{self, Network, NoteSink, Outputs};
use crate::cpu::{CpuNet, CpuNetwork, Precision, Taps, Workspace};
use crate::error::{Error, Result};
use crate::friction_bound::FrictionBound;
use crate::gpu::{GpuContext, GpuNet, GpuNetOptions, PassStats};
use crate::model::config::BANDS;
use crate::model::fold::Folded;
use crate::preprocess::{to_input, Rgb8};
use crate::weights::Weights;
use std::sync::Arc;

pub use crate::backend::{Backend, BackendChoice};

/// A loaded network, ready to run batches.
pub struct Engine {
    weights: Weights,
    /// The CPU network, packed only when the engine runs on the CPU (or falls back to it):
    /// on the GPU alone the host holds no second copy of the weights.
    cpu: Option<CpuNetwork>,
    gpu: Option<GpuNet>,
    choice: BackendChoice,
    backend: Backend,
    /// Which adapter runs the network, or why the engine runs on the CPU.
    note: Option<String>,
    /// Receives the notes of later fallbacks (the CLI prints them).
    sink: Option<NoteSink>,
    /// Preprocessed input of `run_images`, reused across calls.
    input_buf: Vec<f32>,
    precision: Precision,
    /// The conservative friction bound stored with the weights (μ_lo), if any; shared with
    /// every batch's outputs (no copy per batch).
    bound: Option<Arc<FrictionBound>>,
}

/// Outputs of one batch with per-patch accessors.
#[derive(Debug, Clone)]
pub struct BatchOutputs {
    /// The raw outputs.
    pub raw: Outputs,
    /// Which backend computed them.
    pub backend: Backend,
    /// Set when `auto` redid this batch on the CPU after a GPU failure (says why).
    pub note: Option<String>,
    /// The weights' conservative friction bound, which turns μ̂ into μ_lo.
    pub bound: Option<Arc<FrictionBound>>,
}

impl BatchOutputs {
    /// Patches in the batch.
    pub fn len(&self) -> usize {
        self.raw.batch
    }
    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.raw.batch == 0
    }
    /// Patch `i`'s 1550-band spectrum.
    pub fn spectrum(&self, i: usize) -> &[f32] {
        &self.raw.spectrum[i * BANDS..(i + 1) * BANDS]
    }
    /// Patch `i`'s terrain probabilities (one per label), if the weights have a terrain head.
    pub fn terrain_probs(&self, i: usize) -> Option<&[f32]> {
        let p = self.raw.terrain_probs.as_ref()?;
        let k = p.len() / self.raw.batch.max(1);
        Some(&p[i * k..(i + 1) * k])
    }
    /// Patch `i`'s most probable terrain class index.
    pub fn terrain_class(&self, i: usize) -> Option<usize> {
        let p = self.terrain_probs(i)?;
        (0..p.len()).max_by(|&a, &b| p[a].total_cmp(&p[b]))
    }
    /// Patch `i`'s friction coefficient, if the weights have a friction head.
    pub fn friction(&self, i: usize) -> Option<f32> {
        self.raw.friction.as_ref().map(|f| f[i])
    }
    /// Patch `i`'s conservative friction bound μ_lo ([`crate::friction_bound`]), if the
    /// weights have a friction head and carry the bound.
    pub fn friction_lo(&self, i: usize) -> Option<f32> {
        let mu = self.friction(i)?;
        Some(self.bound.as_ref()?.lower(mu, self.terrain_class(i)))
    }
    /// Patch `i`'s texture statistics of x_f (`XF_STATS` values: per-channel means, then
    /// standard deviations), the input of the OOD score ([`crate::ood`]).
    pub fn xf_stats(&self, i: usize) -> &[f32] {
        use crate::model::config::XF_STATS;
        &self.raw.xf_stats[i * XF_STATS..(i + 1) * XF_STATS]
    }
}

impl Engine {
    /// Packs the weights for the chosen backend. With [`BackendChoice::Gpu`] and no usable
    /// adapter this is an error; with `Auto` it falls back to the CPU and records why
    /// ([`Engine::note`]). The rule is [`crate::backend::select`]'s.
    pub fn new(weights: Weights, choice: BackendChoice) -> Result<Engine> {
        Engine::with_gpu_context(weights, choice, backend::gpu_context(choice))
    }

    /// As [`Engine::new`], on a given GPU context (or the error opening one produced).
    /// Tests use it to run on a private device they can break.
    pub fn with_gpu_context(
        weights: Weights,
        choice: BackendChoice,
        ctx: Result<Arc<GpuContext>>,
    ) -> Result<Engine> {
        Engine::with_gpu_context_options(weights, choice, ctx, GpuNetOptions::default())
    }

    /// As [`Engine::with_gpu_context`], building the GPU network with `opts` (memory
    /// budget, tile set, shader checks).
    pub fn with_gpu_context_options(
        weights: Weights,
        choice: BackendChoice,
        ctx: Result<Arc<GpuContext>>,
        opts: GpuNetOptions,
    ) -> Result<Engine> {
        let bound = FrictionBound::from_meta(&weights.meta)
            .map_err(|e| Error::weights(std::path::Path::new(&weights.origin), e.to_string()))?
            .map(Arc::new);
        let folded = Folded::new(&weights.params);
        let sel = backend::select(choice, ctx, "the network", |ctx| {
            GpuNet::with_options(ctx, &folded, opts).map_err(Error::from)
        })?;
        let cpu = sel.gpu.is_none().then(|| CpuNetwork::new(&folded));
        Ok(Engine {
            weights,
            cpu,
            backend: if sel.gpu.is_some() {
                Backend::Gpu
            } else {
                Backend::Cpu
            },
            gpu: sel.gpu,
            choice,
            note: sel.note,
            sink: None,
            input_buf: Vec::new(),
            precision: Precision::F32,
            bound,
        })
    }

    /// As [`Engine::new`], computing in `precision`. bf16 is a CPU path (AMX or AVX-512
    /// BF16): with it, `Auto` runs on the CPU (and says so in [`Engine::note`]), `Gpu` is an
    /// error, and a CPU with neither bf16 instruction set is an error.
    pub fn with_precision(
        weights: Weights,
        choice: BackendChoice,
        precision: Precision,
    ) -> Result<Engine> {
        Engine::with_options(weights, choice, precision, GpuNetOptions::default())
    }

    /// As [`Engine::with_precision`], building the GPU network (when one runs) with `gpu`
    /// (its memory budget — the CLI's `--gpu-memory-mb` — tile set and shader checks).
    pub fn with_options(
        weights: Weights,
        choice: BackendChoice,
        precision: Precision,
        gpu: GpuNetOptions,
    ) -> Result<Engine> {
        if precision == Precision::F32 {
            return Engine::with_gpu_context_options(
                weights,
                choice,
                backend::gpu_context(choice),
                gpu,
            );
        }
        if choice == BackendChoice::Gpu {
            return Err(Error::Input(format!(
                "--precision {} runs on the CPU only; use --backend cpu or auto",
                precision.name()
            )));
        }
        let kernel = crate::cpu::Bf16Kernel::for_precision(precision)?;
        let net = CpuNet::with_precision(&Folded::new(&weights.params), precision)?;
        let mut e = Engine::new(weights, BackendChoice::Cpu)?;
        e.cpu = Some(CpuNetwork {
            net,
            ws: Workspace::default(),
        });
        e.precision = precision;
        if choice == BackendChoice::Auto {
            e.note = Some(format!(
                "{} runs on the CPU ({} kernel)",
                precision.name(),
                kernel.map_or("f32", |k| k.name())
            ));
        }
        Ok(e)
    }

    /// The precision the network computes in.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// Installs a callback for the notes of later fallbacks (a batch redone on the CPU);
    /// each is also in that batch's [`BatchOutputs::note`].
    pub fn set_note_sink(&mut self, sink: NoteSink) {
        self.sink = Some(sink);
    }

    /// Dispatches per pass and kernel time of the last GPU batch (None on the CPU).
    pub fn gpu_stats(&self) -> Option<PassStats> {
        self.gpu.as_ref().map(|g| g.last_stats())
    }

    /// The GPU network, when the engine runs on one (chunk size, stats).
    pub fn gpu_net(&mut self) -> Option<&mut GpuNet> {
        self.gpu.as_mut()
    }

    /// The backend in use.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Which adapter runs the network, or why `Auto` chose the CPU (or went back to it).
    pub fn note(&self) -> Option<&str> {
        self.note.as_deref()
    }

    /// The weights (metadata: labels, trained flag, source).
    pub fn weights(&self) -> &Weights {
        &self.weights
    }

    /// The conservative friction bound the weights carry (μ_lo), if any.
    pub fn friction_bound(&self) -> Option<&FrictionBound> {
        self.bound.as_deref()
    }

    /// Network input side.
    pub fn input_size(&self) -> usize {
        self.weights.params.input_size
    }

    /// Runs a batch of normalised CHW tensors (`batch × 3 × s × s`, s = [`Engine::input_size`]).
    /// Wrong lengths and non-finite values are errors.
    pub fn run_tensor(&mut self, input: &[f32], batch: usize) -> Result<BatchOutputs> {
        let s = self.input_size();
        crate::preprocess::check_batch(batch, s)?;
        let want = batch * 3 * s * s;
        if input.len() != want {
            return Err(Error::Input(format!(
                "input has {} values; a batch of {batch} needs {batch}×3×{s}×{s} = {want}",
                input.len()
            )));
        }
        if let Some(i) = input.iter().position(|v| !v.is_finite()) {
            return Err(Error::Input(format!(
                "input value {i} (patch {}) is {}",
                i / (3 * s * s),
                input[i]
            )));
        }
        let mut note = None;
        if let Some(gpu) = self.gpu.as_mut() {
            match Network::forward(gpu, input, batch) {
                Ok(raw) => {
                    return Ok(BatchOutputs {
                        raw,
                        backend: Backend::Gpu,
                        note: None,
                        bound: self.bound.clone(),
                    })
                }
                Err(Error::Gpu(e)) => {
                    let Some(fb) = backend::runtime_fallback(self.choice, &e, "batch", false)
                    else {
                        return Err(Error::Gpu(e));
                    };
                    if fb.abandon_gpu {
                        self.gpu = None;
                        self.backend = Backend::Cpu;
                    }
                    if let Some(sink) = self.sink.as_mut() {
                        sink(&fb.note);
                    }
                    self.note = Some(fb.note.clone());
                    note = Some(fb.note);
                }
                Err(e) => return Err(e),
            }
        }
        let raw = self.cpu_network().forward(input, batch)?;
        Ok(BatchOutputs {
            raw,
            backend: Backend::Cpu,
            note,
            bound: self.bound.clone(),
        })
    }

    /// Runs a batch of RGB images (any sizes; each is resized to the input size).
    pub fn run_images(&mut self, images: &[Rgb8]) -> Result<BatchOutputs> {
        let s = self.input_size();
        crate::preprocess::check_batch(images.len(), s)?;
        let mut input = std::mem::take(&mut self.input_buf);
        input.clear();
        for img in images {
            to_input(img, s, &mut input);
        }
        let out = self.run_tensor(&input, images.len());
        self.input_buf = input;
        out
    }

    /// Runs one patch on the CPU and returns its intermediate tensors (parity checks).
    pub fn cpu_taps(&mut self, input: &[f32]) -> (Outputs, Taps) {
        let mut t = Taps::default();
        let c = self.cpu_network();
        let o = c.net.forward(&mut c.ws, input, 1, Some(&mut t));
        (o, t)
    }

    /// The CPU network, packed on first use (a GPU engine packs it only when it falls back).
    fn cpu_network(&mut self) -> &mut CpuNetwork {
        let params = &self.weights.params;
        self.cpu
            .get_or_insert_with(|| CpuNetwork::new(&Folded::new(params)))
    }

    /// Bytes of CPU-packed weights the engine holds (0 while it runs on the GPU alone).
    pub fn cpu_weight_bytes(&self) -> usize {
        self.cpu.as_ref().map_or(0, |c| c.net.weight_bytes())
    }
}
