//! Pieces several subcommands share: loading weights, opening the engine, messages.

use crate::engine::{BackendChoice, Engine};
use crate::error::Result;
use crate::weights::{self, Weights};
use std::path::PathBuf;

/// `--weights` and `--labels`, shared by the subcommands that run the network.
#[derive(clap::Args, Debug, Clone)]
pub struct WeightsArgs {
    /// Weights: an engine .safetensors, a reference-layout .safetensors or a torch.save
    /// .pth/.pt. Default: the bundled weights/rsnet-default.safetensors, or, while none is
    /// bundled, a seeded untrained initialisation (outputs say "trained": false).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Terrain class names, comma-separated, overriding those stored with the weights.
    #[arg(long, value_name = "A,B,C", value_delimiter = ',')]
    pub labels: Option<Vec<String>>,
}

impl WeightsArgs {
    /// Loads the chosen weights and tells stderr what they are.
    pub fn load(&self) -> Result<Weights> {
        let w = match &self.weights {
            Some(p) => weights::load(p, self.labels.clone())?,
            None => {
                let mut w = weights::load_default()?;
                if let Some(l) = &self.labels {
                    // Re-check the override against the default's head.
                    let p = std::path::Path::new(&w.origin).to_path_buf();
                    match w.params.terrain.as_ref().map(|h| h.outputs()) {
                        None => {
                            return Err(crate::Error::weights(
                                p,
                                format!(
                                    "--labels gives {} names but the default weights have no terrain head",
                                    l.len()
                                ),
                            ))
                        }
                        Some(k) if k != l.len() => {
                            let stored = w
                                .meta
                                .labels
                                .as_ref()
                                .map(|s| format!(" ({})", s.join(",")))
                                .unwrap_or_default();
                            return Err(crate::Error::weights(
                                p,
                                format!(
                                    "--labels gives {} names ({}) but the default weights' terrain head has {k} classes{stored}",
                                    l.len(),
                                    l.join(",")
                                ),
                            ));
                        }
                        Some(_) => {}
                    }
                    w.meta.labels = Some(l.clone());
                }
                w
            }
        };
        if !w.meta.trained {
            eprintln!(
                "rsnet: weights {}: {} — outputs are not meaningful",
                w.origin, w.meta.source
            );
        }
        Ok(w)
    }
}

/// The library's backend choice for the CLI's backend flag (they are one type).
pub fn choice(b: super::BackendArg) -> BackendChoice {
    b
}

/// Opens the engine, prints which backend runs (and why, when `auto` fell back), and has
/// later fallback notes printed as they happen.
pub fn open_engine(w: Weights, b: super::BackendArg) -> Result<Engine> {
    open_engine_with(w, b, crate::cpu::Precision::F32)
}

/// [`open_engine`] in a given precision.
pub fn open_engine_with(
    w: Weights,
    b: super::BackendArg,
    precision: crate::cpu::Precision,
) -> Result<Engine> {
    open_engine_gpu(w, b, precision, GpuArgs::default())
}

/// [`open_engine_with`] with the GPU flags (`--gpu-memory-mb`).
pub fn open_engine_gpu(
    w: Weights,
    b: super::BackendArg,
    precision: crate::cpu::Precision,
    gpu: GpuArgs,
) -> Result<Engine> {
    let mut e = Engine::with_options(w, choice(b), precision, gpu.options())?;
    let backend = e.backend().name();
    match e.note() {
        Some(n) if first_time(n) => eprintln!("rsnet: backend {backend} ({n})"),
        Some(_) => {}
        None => eprintln!("rsnet: backend {backend}"),
    }
    e.set_note_sink(Box::new(|n| eprintln!("rsnet: {n}")));
    Ok(e)
}

/// Whether `note` is new to this process: why `auto` chose the CPU is said once per run,
/// not once per engine or planner it opens.
fn first_time(note: &str) -> bool {
    static SAID: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let mut said = SAID.lock().unwrap_or_else(|e| e.into_inner());
    if said.iter().any(|s| s == note) {
        return false;
    }
    said.push(note.to_string());
    true
}

/// Opens a planner on the chosen backend and prints why `auto` chose the CPU, when it did;
/// later fallback notes are printed as they happen.
pub fn open_planner(
    b: super::BackendArg,
    cfg: crate::planner::PlannerConfig,
    map: &crate::planner::CostMap,
) -> Result<Box<dyn crate::planner::Planner>> {
    let mut p = crate::planner::new_planner(b, cfg, map)?;
    if let Some(n) = p.note() {
        if !n.starts_with("on ") && first_time(n) {
            eprintln!("rsnet: planner: backend cpu ({n})");
        }
    }
    p.set_note_sink(Box::new(|n| eprintln!("rsnet: planner: {n}")));
    Ok(p)
}

/// `--weights`, `--labels` and `--backend`: what every subcommand that runs the network takes.
#[derive(clap::Args, Debug, Clone)]
pub struct EngineArgs {
    #[command(flatten)]
    /// Which weights.
    pub weights: WeightsArgs,
    /// Where the network runs.
    #[arg(long, value_enum, default_value_t = super::BackendArg::Auto)]
    pub backend: super::BackendArg,
    /// Arithmetic of the CPU network: f32, or bf16 products with f32 sums (AMX or AVX-512
    /// BF16; CPU only).
    #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
    pub precision: PrecisionArg,
    #[command(flatten)]
    /// GPU network options.
    pub gpu: GpuArgs,
}

/// The most `--gpu-memory-mb` accepts: 16 TiB, beyond any card, so a typo of extra digits
/// is an error rather than "no budget".
pub const MAX_GPU_MEMORY_MB: u64 = 16 << 20;

/// `--gpu-memory-mb`: the one definition, flattened into every subcommand that runs the
/// network (through [`EngineArgs`], and `finetune`).
#[derive(clap::Args, Debug, Clone, Copy, Default)]
pub struct GpuArgs {
    /// GPU memory in MiB the network may use for its weights and one pass: the patches per
    /// pass are capped so both fit (a batch runs in more passes). Overrides
    /// RSNET_GPU_MEMORY_MB. Default: half the host's available memory on an integrated or
    /// CPU adapter, only the adapter's binding limits on a discrete card. Ignored on the CPU.
    #[arg(long = "gpu-memory-mb", value_name = "MiB", value_parser = parse_gpu_memory_mb)]
    pub gpu_memory_mb: Option<u64>,
}

impl GpuArgs {
    /// The GPU network's options these flags ask for (the rest from the environment).
    pub fn options(&self) -> crate::gpu::GpuNetOptions {
        crate::gpu::GpuNetOptions {
            memory_budget: self.gpu_memory_mb.map(|mb| mb << 20),
            ..Default::default()
        }
    }
}

/// A whole number of MiB in 1..=[`MAX_GPU_MEMORY_MB`].
fn parse_gpu_memory_mb(s: &str) -> std::result::Result<u64, String> {
    match s.trim().parse::<u64>() {
        Ok(mb) if (1..=MAX_GPU_MEMORY_MB).contains(&mb) => Ok(mb),
        _ => Err(format!(
            "not a whole number of MiB from 1 to {MAX_GPU_MEMORY_MB} (16 TiB)"
        )),
    }
}

/// `--precision`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PrecisionArg {
    /// f32 everywhere.
    #[default]
    F32,
    /// bf16 weights and activations, f32 accumulation.
    Bf16,
}

impl From<PrecisionArg> for crate::cpu::Precision {
    fn from(p: PrecisionArg) -> Self {
        match p {
            PrecisionArg::F32 => crate::cpu::Precision::F32,
            PrecisionArg::Bf16 => crate::cpu::Precision::Bf16,
        }
    }
}

impl EngineArgs {
    /// Loads the weights and opens the engine, telling stderr what runs.
    pub fn open(&self) -> Result<Engine> {
        self.open_weights(self.weights.load()?)
    }

    /// Opens the engine on weights already loaded, telling stderr what runs.
    pub fn open_weights(&self, w: Weights) -> Result<Engine> {
        open_engine_gpu(w, self.backend, self.precision.into(), self.gpu)
    }
}

/// A progress bar over `len` items: `[label ]bar pos/len unit rate eta`.
pub fn progress_bar(len: u64, label: &str, unit: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    let sep = if label.is_empty() { "" } else { " " };
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{label}{sep}{{bar:40}} {{pos}}/{{len}} {unit} {{per_sec}} {{eta}}"
        ))
        .expect("template"),
    );
    bar
}

/// `n` comma-separated finite numbers given to `--flag`, or an error naming the flag.
pub fn parse_floats(s: &str, n: usize, flag: &str) -> Result<Vec<f32>> {
    let v: std::result::Result<Vec<f32>, _> =
        s.split(',').map(|t| t.trim().parse::<f32>()).collect();
    match v {
        Ok(v) if v.len() == n && v.iter().all(|x| x.is_finite()) => Ok(v),
        _ => Err(crate::Error::Input(format!(
            "--{flag} must be {n} finite comma-separated numbers (got {s:?})"
        ))),
    }
}

/// clap value parser for `N` comma-separated finite numbers (`--start x,y,theta`): a value
/// that does not parse is a usage error, exit 2 with the usage line, like every value clap
/// checks. Returns the text, which [`parse_floats`] then reads.
pub fn numbers<const N: usize>(s: &str) -> std::result::Result<String, String> {
    parse_floats(s, N, "")
        .map(|_| s.to_string())
        .map_err(|_| format!("must be {N} finite comma-separated numbers"))
}

/// clap value parser for `--ground`: `range,half_width,res` or `x_min,x_max,y_min,y_max,res`.
pub fn ground_numbers(s: &str) -> std::result::Result<String, String> {
    numbers::<3>(s)
        .or_else(|_| numbers::<5>(s))
        .map_err(|_| "must be 3 (range,half_width,res) or 5 (x_min,x_max,y_min,y_max,res) finite comma-separated numbers".to_string())
}

/// An f32 as a JSON number with the f32's shortest digits (`0.05`). `json!(x)` widens an
/// f32 to f64 first and prints `0.05000000074505806`; serialising a struct with f32 fields
/// through `serde_json::to_string` needs no help.
pub fn json_f32(x: f32) -> serde_json::Value {
    // The f32's shortest decimal, read back as f64, prints with the same digits.
    match serde_json::Number::from_f64(format!("{x}").parse::<f64>().unwrap_or(f64::NAN)) {
        Some(n) => serde_json::Value::Number(n),
        None => serde_json::Value::Null,
    }
}

#[cfg(test)]
mod tests {
    use super::json_f32;

    #[test]
    fn number_lists_are_checked_when_parsed() {
        assert_eq!(super::numbers::<3>("1,-2,0.5").as_deref(), Ok("1,-2,0.5"));
        for bad in ["1,1", "1,2,3,4", "1,x,0", "1,nan,0", ""] {
            let e = super::numbers::<3>(bad).unwrap_err();
            assert_eq!(e, "must be 3 finite comma-separated numbers", "{bad}");
        }
        assert!(super::ground_numbers("8,4,0.05").is_ok());
        assert!(super::ground_numbers("0,8,-4,4,0.05").is_ok());
        assert!(super::ground_numbers("8,4").is_err());
    }

    #[test]
    fn gpu_memory_mb_takes_whole_mib_in_range() {
        use super::parse_gpu_memory_mb as p;
        assert_eq!(p("512"), Ok(512));
        assert_eq!(p("1"), Ok(1));
        assert_eq!(p("16777216"), Ok(16 << 20));
        for bad in [
            "0",
            "-5",
            "16777217",
            "99999999999999999999",
            "1.5",
            "lots",
            "",
        ] {
            let e = p(bad).unwrap_err();
            assert!(e.contains("whole number of MiB"), "{bad}: {e}");
        }
    }

    #[test]
    fn json_f32_prints_the_f32_digits() {
        assert_eq!(json_f32(0.05).to_string(), "0.05");
        assert_eq!(json_f32(-3.4139893e-7).to_string(), "-3.4139893e-7");
        assert_eq!(json_f32(2.0).to_string(), "2.0");
        assert_eq!(json_f32(f32::NAN), serde_json::Value::Null);
        assert_eq!(
            serde_json::json!(0.05f32).to_string(),
            "0.05000000074505806"
        );
    }
}
