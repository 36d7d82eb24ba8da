//! What a robot's perception loop does with the library: load weights once, then every
//! frame run the batch of patches it cut out, reusing the engine's buffers.
//!
//! ```text
//! cargo run --release --example robot_loop -- [WEIGHTS] [IMAGE...]
//! ```
//! Without arguments it uses the bundled default weights and synthetic patches.

use rsnet::engine::{BackendChoice, Engine};
use rsnet::preprocess::{load_image, Rgb8};

fn main() -> Result<(), rsnet::Error> {
    let mut args = std::env::args().skip(1);
    let weights = match args.next() {
        Some(p) => rsnet::weights::load(p.as_ref(), None)?,
        None => rsnet::weights::load_default()?,
    };
    let images: Vec<Rgb8> = args
        .map(|p| load_image(p.as_ref()))
        .collect::<Result<_, _>>()?;
    let patches = if images.is_empty() {
        println!("[perception] no images given: 4 synthetic colour gradients stand in for camera patches");
        synthetic_patches(4)
    } else {
        images
    };

    let mut engine = Engine::new(weights, BackendChoice::Auto)?;
    let w = engine.weights();
    println!(
        "[perception] weights {} ({}), backend {}{}",
        w.origin,
        if w.meta.trained {
            "trained"
        } else {
            "untrained: outputs not meaningful"
        },
        engine.backend().name(),
        engine.note().map(|n| format!(" ({n})")).unwrap_or_default()
    );
    let labels = engine.weights().meta.labels.clone().unwrap_or_default();
    let ood = rsnet::ood::OodStats::from_meta(&engine.weights().meta)?;
    for frame in 0..3 {
        let t = std::time::Instant::now();
        let out = engine.run_images(&patches)?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        println!(
            "[perception] frame {frame}: {} patches in {ms:.1} ms ({:.1} Hz)",
            out.len(),
            1e3 / ms
        );
        for i in 0..out.len() {
            let terrain = match (out.terrain_class(i), out.terrain_probs(i)) {
                (Some(k), Some(p)) => format!(
                    "{} ({:.0} %)",
                    labels.get(k).map_or("?", |s| s.as_str()),
                    100.0 * p[k]
                ),
                _ => "no terrain head".into(),
            };
            let friction = out
                .friction(i)
                .map_or("no friction head".into(), |mu| format!("μ {mu:.2}"));
            let novelty = match &ood {
                Some(st) => {
                    let s = st.score(out.xf_stats(i))?;
                    if f64::from(s) > st.train_p99 {
                        format!(", UNFAMILIAR surface (OOD {s:.1} > {:.1})", st.train_p99)
                    } else {
                        String::new()
                    }
                }
                None => String::new(),
            };
            let peak = out.spectrum(i).iter().cloned().fold(0f32, f32::max);
            println!(
                "[perception]   patch {i}: {terrain}, {friction}, reflectance peak {peak:.2}{novelty}"
            );
        }
    }
    Ok(())
}

/// Smooth coloured gradients standing in for camera patches.
fn synthetic_patches(n: usize) -> Vec<Rgb8> {
    (0..n)
        .map(|k| {
            let (w, h) = (96, 80);
            let data = (0..w * h)
                .flat_map(|p| {
                    let (x, y) = (p % w, p / w);
                    [
                        (x * 255 / w) as u8,
                        (y * 255 / h) as u8,
                        (40 * k % 256) as u8,
                    ]
                })
                .collect();
            Rgb8::new(w, h, data).expect("sizes match")
        })
        .collect()
}
