//! `rsnet map`: an image (and optionally its segment mask) → terrain, friction and OOD maps
//! aligned with the image, and a ground cost map `rsnet plan` reads.

use super::common::{parse_floats, EngineArgs};
use crate::error::{Error, Result};
use crate::perception::ground::{ground_grid, PinholeCamera, Projection};
use crate::perception::segments::Segmentation;
use crate::perception::{self, layers, render, CostRules, MapOptions};
use crate::preprocess::load_image;
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `rsnet map`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    engine: EngineArgs,
    /// Segment mask (PNG, same size as the image): each distinct value is one segment, e.g.
    /// SAM's masks saved as an index image: 8/16-bit grey, or RGB(A) read as
    /// `r<<16 | g<<8 | b` (alpha ignored). Default: a grid of --cell.
    #[arg(long, value_name = "MASK")]
    segments: Option<PathBuf>,
    /// Mask value that belongs to no segment (unsegmented pixels; for RGB masks
    /// `r<<16 | g<<8 | b`).
    #[arg(long, value_name = "VALUE", requires = "segments")]
    background: Option<u32>,
    /// Side of the grid cells (pixels) when no --segments mask is given.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..))]
    cell: u32,
    /// Segments whose largest inscribed square is smaller (pixels) are left unclassified.
    #[arg(long, default_value_t = 16)]
    min_side: usize,
    /// Patches per batch.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=4096))]
    batch: u32,
    /// Traversal cost overrides `class=cost` (costmap_2d 0..=252, 253/254 lethal, 255
    /// unknown); other classes use the built-in table (see the README).
    #[arg(long, value_name = "CLASS=N,...", value_delimiter = ',')]
    costs: Vec<String>,
    /// What OOD outlier segments cost: `unknown` (255, the planner's unknown-cell cost) or
    /// `class` (their predicted class's cost).
    #[arg(long, value_enum, default_value_t = OutlierCost::Unknown)]
    outliers: OutlierCost,
    /// Top-down projection: metres per image pixel (the default projection).
    #[arg(long, default_value_t = 0.05, conflicts_with = "camera")]
    resolution: f32,
    /// Camera projection onto flat ground instead: `fx,fy,cx,cy,height_m,pitch_deg`
    /// (pinhole, looking forward, pitched down).
    #[arg(long, value_name = "FX,FY,CX,CY,H,PITCH", allow_hyphen_values = true)]
    camera: Option<String>,
    /// Ground grid for --camera: `range_m,half_width_m,resolution_m`.
    #[arg(
        long,
        default_value = "8,4,0.05",
        value_name = "RANGE,HALF_WIDTH,RES",
        requires = "camera"
    )]
    ground: String,
    /// Output directory (created).
    #[arg(short, long, value_name = "DIR")]
    out: PathBuf,
    /// The image (PNG or JPEG).
    #[arg(value_name = "IMAGE")]
    image: PathBuf,
}

/// `--outliers` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutlierCost {
    /// 255: the planner charges its unknown-cell cost.
    Unknown,
    /// The predicted class's cost.
    Class,
}

fn parse_costs(items: &[String]) -> Result<Vec<(String, u8)>> {
    items
        .iter()
        .filter(|s| !s.trim().is_empty())
        .map(|s| {
            let (n, c) = s
                .split_once('=')
                .ok_or_else(|| Error::Input(format!("--costs: \"{s}\" is not CLASS=N")))?;
            let c: u8 = c.trim().parse().map_err(|_| {
                Error::Input(format!(
                    "--costs: cost in \"{s}\" must be an integer 0..=255"
                ))
            })?;
            Ok((n.trim().to_string(), c))
        })
        .collect()
}

fn projection(a: &Args) -> Result<Projection> {
    match &a.camera {
        None => {
            if !(a.resolution.is_finite() && a.resolution > 0.0) {
                return Err(Error::Input(format!(
                    "--resolution must be > 0 (got {})",
                    a.resolution
                )));
            }
            Ok(Projection::TopDown {
                resolution: a.resolution,
            })
        }
        Some(c) => {
            let v = parse_floats(c, 6, "camera")?;
            let g = parse_floats(&a.ground, 3, "ground")?;
            let camera = PinholeCamera {
                fx: v[0],
                fy: v[1],
                cx: v[2],
                cy: v[3],
                height: v[4],
                pitch: v[5].to_radians(),
            };
            camera.validate()?;
            Ok(Projection::Camera {
                camera,
                range: g[0],
                half_width: g[1],
                resolution: g[2],
            })
        }
    }
}

/// Runs `rsnet map`.
pub fn run(a: Args) -> Result<()> {
    // Check everything cheap before loading weights or running the network.
    let proj = projection(&a)?;
    let overrides = parse_costs(&a.costs)?;
    let image = load_image(&a.image)?;
    let seg = match &a.segments {
        Some(m) => {
            let s = Segmentation::load(m, a.background)?;
            if (s.width(), s.height()) != (image.width, image.height) {
                return Err(Error::Input(format!(
                    "segment mask {} is {}×{} but the image {} is {}×{}",
                    m.display(),
                    s.width(),
                    s.height(),
                    a.image.display(),
                    image.width,
                    image.height
                )));
            }
            s
        }
        None => Segmentation::grid(image.width, image.height, a.cell as usize)?,
    };
    layers::check_segmentation(&seg)?;
    let mut engine = a.engine.open()?;
    let labels = layers::terrain_labels(engine.weights())?;
    let mut rules = CostRules::for_labels(&labels, &overrides)?;
    if a.outliers == OutlierCost::Class {
        rules.outlier = None;
    }
    let trained = engine.weights().meta.trained;
    let ood = crate::ood::OodStats::from_meta(&engine.weights().meta)?;
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;

    let opts = MapOptions {
        min_side: a.min_side,
        batch: a.batch as usize,
    };
    let bar = super::common::progress_bar(0, "", "segments");
    let maps = perception::map_image(&mut engine, &image, seg, &opts, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();

    let (w, h) = (image.width, image.height);
    let out = &a.out;
    // machine-readable maps
    let seg_ids = layers::segment_ids(&maps);
    let seg_ids = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w as u32, h as u32, seg_ids)
        .expect("one id per pixel");
    crate::io::write_png_atomic(&out.join("segment_ids.png"), &seg_ids.into())?;
    let label_ids = layers::label_ids(&maps);
    let label_ids =
        image::GrayImage::from_raw(w as u32, h as u32, label_ids).expect("one label per pixel");
    crate::io::write_png_atomic(&out.join("label_ids.png"), &label_ids.into())?;
    let spectra: Vec<u8> = maps.spectra.iter().flat_map(|v| v.to_le_bytes()).collect();
    crate::io::write_atomic(&out.join("spectra.f32"), &spectra)?;
    let cost = ground_grid(&proj, w, h, |x, y| rules.cost(&maps, x, y))?;
    cost.save(out.join("costmap.yaml"))?;
    // pictures
    let png = |name: &str, px: Vec<u8>| -> Result<()> {
        crate::io::write_atomic(
            &out.join(name),
            &crate::plot::png_bytes(w as u32, h as u32, &px)?,
        )
    };
    png("labels.png", render::labels_rgb(&maps))?;
    png("friction.png", render::friction_rgb(&maps))?;
    match &ood {
        Some(st) => png("ood.png", render::ood_rgb(&maps, st.train_p99))?,
        // no statistics: leave no ood.png from an earlier run behind
        None => match std::fs::remove_file(out.join("ood.png")) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(Error::io(out.join("ood.png"), e))
            }
            _ => {}
        },
    }
    render::overview_png(
        &out.join("overview.png"),
        &image,
        &maps,
        ood.as_ref().map(|s| s.train_p99),
    )?;

    let classified = maps.segments.iter().filter(|s| s.square.is_some()).count();
    let outliers = maps.segments.iter().filter(|s| s.outlier).count();
    let mut per_class = vec![0usize; labels.len()];
    for y in 0..h {
        for x in 0..w {
            if let Some(l) = maps.at(x, y).and_then(|s| s.label) {
                per_class[l] += 1;
            }
        }
    }
    let summary = json!({
        "image": a.image.display().to_string(),
        "width": w, "height": h,
        "backend": engine.backend().name(),
        "trained": trained,
        "labels": labels,
        "class_costs": rules.class_costs,
        "segments": maps.segments.len(),
        "classified": classified,
        "ood_outliers": outliers,
        "ood_threshold": ood.as_ref().map(|s| s.train_p99),
        "pixels_per_class": labels.iter().cloned().zip(per_class)
            .map(|(k, v)| (k, json!(v))).collect::<serde_json::Map<_, _>>(),
        "costmap": {"yaml": out.join("costmap.yaml").display().to_string(),
                     "width": cost.width(), "height": cost.height(), "resolution": cost.resolution(),
                     "origin": cost.origin()},
        "out": out.display().to_string(),
    });
    let mut doc = summary.clone();
    doc["segment_results"] = json!(maps.segments);
    crate::io::write_atomic(
        &out.join("segments.json"),
        serde_json::to_string_pretty(&doc)
            .expect("serialisable")
            .as_bytes(),
    )?;
    println!("{summary}");
    Ok(())
}
