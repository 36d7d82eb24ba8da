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
        synthetic_patches(4)
    } else {
        images
    };

    let mut engine = Engine::new(weights, BackendChoice::Auto)?;
    eprintln!(
        "backend: {} {}",
        engine.backend().name(),
        engine.note().unwrap_or("")
    );
    for frame in 0..3 {
        let t = std::time::Instant::now();
        let out = engine.run_images(&patches)?;
        let labels = engine.weights().meta.labels.clone();
        for i in 0..out.len() {
            let peak = out.spectrum(i).iter().cloned().fold(0f32, f32::max);
            let class = out
                .terrain_class(i)
                .and_then(|k| labels.as_ref().map(|l| l[k].clone()));
            println!("frame {frame} patch {i}: spectrum peak {peak:.3}, terrain {class:?}, friction {:?}", out.friction(i));
        }
        eprintln!(
            "frame {frame}: {} patches in {:.1} ms",
            out.len(),
            t.elapsed().as_secs_f64() * 1e3
        );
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
