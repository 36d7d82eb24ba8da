//! `rsnet convert`: a PyTorch checkpoint (or reference safetensors) to the engine's file.

use crate::error::Result;
use std::path::PathBuf;

/// Arguments of `rsnet convert`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// torch.save checkpoint (.pth/.pt, zip format) or reference-layout .safetensors.
    #[arg(value_name = "CHECKPOINT")]
    input: PathBuf,
    /// Output .safetensors.
    #[arg(short, long, value_name = "OUT")]
    output: PathBuf,
    /// Terrain class names, comma-separated (one per terrain-head output).
    #[arg(long, value_name = "A,B,C", value_delimiter = ',')]
    labels: Option<Vec<String>>,
    /// Store tensors as f16 (half the size; the engine computes in f32).
    #[arg(long)]
    f16: bool,
    /// Mark the weights as untrained (e.g. a seeded initialisation).
    #[arg(long)]
    untrained: bool,
}

/// Runs `rsnet convert`.
pub fn run(a: Args) -> Result<()> {
    let mut w = crate::weights::load(&a.input, a.labels)?;
    if a.untrained {
        w.meta.trained = false;
    }
    crate::weights::save(&a.output, &w, a.f16)?;
    let h = w.params.heads();
    let summary = serde_json::json!({
        "output": a.output.display().to_string(),
        "source": w.meta.source,
        "input_size": w.params.input_size,
        "terrain_classes": h.terrain,
        "labels": w.meta.labels,
        "friction_head": h.friction,
        "trained": w.meta.trained,
        "dtype": if a.f16 { "f16" } else { "f32" },
    });
    println!("{summary}");
    Ok(())
}
