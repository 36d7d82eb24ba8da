//! The built-in segmenters against scikit-image: on three small images (two of its sample
//! photographs and a mosaic of test-subset patches; `python/make_segment_goldens.py`), the
//! boundaries of our SLIC and Felzenszwalb–Huttenlocher agree with scikit-image's to within
//! 2 px (boundary precision and recall), while on the photographs a regular grid with as many
//! cells does not.
//! Labels are not compared: seeds, tie orders and search windows differ by design.

use rsnet::perception::felzenszwalb::FelzenszwalbParams;
use rsnet::perception::segmenter::{first_stage, Method};
use rsnet::perception::segments::Segmentation;
use rsnet::perception::slic::SlicParams;
use rsnet::preprocess::load_image;
use std::path::Path;

fn dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/segmenters")
}

/// Fraction of `a`'s boundary pixels with a `b` boundary pixel within `tol` (Chebyshev).
fn within(a: &[bool], b: &[bool], w: usize, h: usize, tol: usize) -> f64 {
    let (mut n, mut hit) = (0usize, 0usize);
    for y in 0..h {
        for x in 0..w {
            if !a[y * w + x] {
                continue;
            }
            n += 1;
            let near = (y.saturating_sub(tol)..(y + tol + 1).min(h))
                .any(|yy| (x.saturating_sub(tol)..(x + tol + 1).min(w)).any(|xx| b[yy * w + xx]));
            hit += near as usize;
        }
    }
    hit as f64 / n.max(1) as f64
}

fn reference(name: &str, method: &str) -> Vec<bool> {
    let p = dir().join(format!("{name}_{method}.png"));
    image::open(&p)
        .unwrap()
        .to_luma8()
        .as_raw()
        .iter()
        .map(|&v| v > 127)
        .collect()
}

/// (precision, recall) of our boundaries against scikit-image's, and of a grid's.
fn agreement(name: &str, method: &str, m: &Method) -> ((f64, f64), (f64, f64), usize) {
    let img = load_image(&dir().join(format!("{name}.png"))).unwrap();
    let (w, h) = (img.width, img.height);
    let (labels, n) = first_stage(&img, m);
    let ours = Segmentation::from_ids(w, h, labels).boundaries();
    let refb = reference(name, method);
    let cell = (((w * h) as f64 / n as f64).sqrt().round() as usize).max(2);
    let grid = Segmentation::grid(w, h, cell).unwrap().boundaries();
    (
        (within(&ours, &refb, w, h, 2), within(&refb, &ours, w, h, 2)),
        (within(&grid, &refb, w, h, 2), within(&refb, &grid, w, h, 2)),
        n,
    )
}

#[test]
fn slic_boundaries_agree_with_scikit_image() {
    let m = Method::Slic(SlicParams {
        n_segments: 100,
        compactness: 10.0,
        iterations: 10,
        min_size_factor: 0.5,
    });
    for name in ["astronaut", "coffee", "mosaic"] {
        let ((p, r), (gp, gr), n) = agreement(name, "slic", &m);
        eprintln!(
            "slic {name}: {n} segments, precision {p:.3} recall {r:.3} (grid {gp:.3} {gr:.3})"
        );
        // ±S search windows (scikit-image: ±2S) move some boundaries by more than 2 px
        assert!(
            p > 0.75 && r > 0.75,
            "slic {name}: precision {p:.3}, recall {r:.3}"
        );
        if name != "mosaic" {
            // (the mosaic's tile edges are a grid: a grid agrees with them too)
            assert!(
                gp + gr < p + r - 0.15,
                "slic {name}: a grid scores {gp:.3}/{gr:.3}"
            );
        }
    }
}

#[test]
fn felzenszwalb_boundaries_agree_with_scikit_image() {
    let m = Method::Felzenszwalb(FelzenszwalbParams {
        scale: 100.0,
        sigma: 0.8,
        min_size: 20,
    });
    for name in ["astronaut", "coffee", "mosaic"] {
        let ((p, r), (gp, gr), n) = agreement(name, "felzenszwalb", &m);
        eprintln!("felzenszwalb {name}: {n} segments, precision {p:.3} recall {r:.3} (grid {gp:.3} {gr:.3})");
        assert!(
            p > 0.85 && r > 0.85,
            "felzenszwalb {name}: precision {p:.3}, recall {r:.3}"
        );
        if name != "mosaic" {
            assert!(
                gp + gr < p + r - 0.15,
                "felzenszwalb {name}: a grid scores {gp:.3}/{gr:.3}"
            );
        }
    }
}
