//! Patches at the training scale, and their fusion per segment.
//!
//! The network was trained on small patches (the stand-in: 64 px) enlarged to its input
//! size, so a segment's largest square shown whole — often 300 px and more — has textures
//! several times finer than anything it learnt. Instead each segment gives up to `n` crops of
//! the training patch size, laid out without overlap inside its largest square, and the
//! network's outputs over those crops are fused: mean class probabilities, mean μ, mean
//! spectrum, mean OOD score, with their spread across crops reported. This is also the
//! improvement the RS-Net paper proposes in its future work (several patches per region).
//!
//! Why 2 crops by default, measured: with the 64² default, 1, 2 and 4 crops a segment give
//! the same pixel accuracy on the whole-frame test (0.802, `tests/whole_frame.rs`), and the
//! network is most of a frame's time — 1280×720, 32 segments, 2-core Zen 3: 1.09 frames/s
//! at 4 crops, 1.99 at 2, 3.02 at 1 (`BENCHMARKS.md`). Two keep a crop-to-crop spread and
//! agreement for each segment (`SegmentResult::spread`), which one crop cannot give; `--crops`
//! trades the rest (the noise of a mean falls as 1/√n).

use super::segments::Square;

/// Default crops per segment (see the module docs).
pub const DEFAULT_CROPS: usize = 2;

/// Up to `n` squares of side `patch` inside `sq`, without overlap, spread evenly over it
/// (empty when `sq` is smaller than one patch). With `m` = min(⌈√n⌉, ⌊side / patch⌋) tiles a
/// side, the tiles sit at evenly spaced offsets from one edge to the other; `n` of the m²
/// are taken evenly in raster order.
pub fn crop_squares(sq: Square, patch: usize, n: usize) -> Vec<Square> {
    if patch == 0 || n == 0 || sq.side < patch {
        return Vec::new();
    }
    let per_side = (n as f64).sqrt().ceil() as usize;
    let m = per_side.min(sq.side / patch).max(1);
    let offset = |j: usize| -> usize {
        if m == 1 {
            (sq.side - patch) / 2
        } else {
            ((j * (sq.side - patch)) as f64 / (m - 1) as f64).round() as usize
        }
    };
    let tiles: Vec<Square> = (0..m * m)
        .map(|t| Square {
            x: sq.x + offset(t % m),
            y: sq.y + offset(t / m),
            side: patch,
        })
        .collect();
    let take = n.min(tiles.len());
    if take == tiles.len() {
        return tiles;
    }
    (0..take)
        .map(|i| {
            let t = if take == 1 {
                tiles.len() / 2
            } else {
                ((i * (tiles.len() - 1)) as f64 / (take - 1) as f64).round() as usize
            };
            tiles[t]
        })
        .collect()
}

/// The network's outputs for one crop.
#[derive(Clone, Debug)]
pub struct CropOutput<'a> {
    /// The 1550-band spectrum.
    pub spectrum: &'a [f32],
    /// Terrain class probabilities.
    pub probabilities: Option<&'a [f32]>,
    /// Friction μ.
    pub friction: Option<f32>,
    /// OOD score.
    pub ood: Option<f32>,
}

/// A segment's outputs fused over its crops.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Fused {
    /// Crops fused.
    pub crops: usize,
    /// Mean spectrum.
    #[serde(skip)]
    pub spectrum: Vec<f32>,
    /// Mean class probabilities.
    pub probabilities: Option<Vec<f32>>,
    /// Their standard deviation across crops, per class.
    pub probabilities_std: Option<Vec<f32>>,
    /// The most probable class of the mean probabilities.
    pub label: Option<usize>,
    /// Fraction of crops whose own most probable class is `label`.
    pub agreement: Option<f32>,
    /// Mean μ.
    pub friction: Option<f32>,
    /// Its standard deviation across crops.
    pub friction_std: Option<f32>,
    /// Mean OOD score.
    pub ood: Option<f32>,
    /// Its standard deviation across crops.
    pub ood_std: Option<f32>,
}

/// Mean and population standard deviation of `v` (accumulated in f64, so `n` equal values
/// give exactly that value and a spread of 0).
fn mean_std(v: impl Iterator<Item = f32> + Clone) -> (f32, f32) {
    let n = v.clone().count().max(1) as f64;
    let m = v.clone().map(f64::from).sum::<f64>() / n;
    let var = v.map(|x| (f64::from(x) - m).powi(2)).sum::<f64>() / n;
    (m as f32, var.sqrt() as f32)
}

fn argmax(p: &[f32]) -> usize {
    (0..p.len())
        .max_by(|&a, &b| p[a].total_cmp(&p[b]).then(b.cmp(&a)))
        .unwrap_or(0)
}

/// Fuses the outputs of one segment's crops (at least one).
pub fn fuse(crops: &[CropOutput]) -> Fused {
    assert!(!crops.is_empty(), "a fused segment has at least one crop");
    let bands = crops[0].spectrum.len();
    let spectrum = (0..bands)
        .map(|b| mean_std(crops.iter().map(|c| c.spectrum[b])).0)
        .collect();
    let opt = |f: &dyn Fn(&CropOutput) -> Option<f32>| -> (Option<f32>, Option<f32>) {
        if crops.iter().all(|c| f(c).is_some()) {
            let (m, s) = mean_std(crops.iter().map(|c| f(c).expect("checked")));
            (Some(m), Some(s))
        } else {
            (None, None)
        }
    };
    let (friction, friction_std) = opt(&|c| c.friction);
    let (ood, ood_std) = opt(&|c| c.ood);
    let (mut probabilities, mut probabilities_std, mut label, mut agreement) =
        (None, None, None, None);
    if crops.iter().all(|c| c.probabilities.is_some()) {
        let k = crops[0].probabilities.expect("checked").len();
        let (m, s): (Vec<f32>, Vec<f32>) = (0..k)
            .map(|j| mean_std(crops.iter().map(|c| c.probabilities.expect("checked")[j])))
            .unzip();
        let l = argmax(&m);
        let agree = crops
            .iter()
            .filter(|c| argmax(c.probabilities.expect("checked")) == l)
            .count();
        agreement = Some(agree as f32 / crops.len() as f32);
        label = Some(l);
        probabilities = Some(m);
        probabilities_std = Some(s);
    }
    Fused {
        crops: crops.len(),
        spectrum,
        probabilities,
        probabilities_std,
        label,
        agreement,
        friction,
        friction_std,
        ood,
        ood_std,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crops_tile_the_square_without_overlap() {
        let sq = Square {
            x: 10,
            y: 20,
            side: 200,
        };
        let c = crop_squares(sq, 64, 4);
        assert_eq!(c.len(), 4);
        assert_eq!(
            c[0],
            Square {
                x: 10,
                y: 20,
                side: 64
            }
        );
        assert_eq!(
            c[3],
            Square {
                x: 146,
                y: 156,
                side: 64
            }
        );
        // one crop: centred
        assert_eq!(
            crop_squares(sq, 64, 1),
            vec![Square {
                x: 78,
                y: 88,
                side: 64
            }]
        );
        // a square of 100 px holds one 64-px crop whatever n asks
        assert_eq!(
            crop_squares(
                Square {
                    x: 0,
                    y: 0,
                    side: 100
                },
                64,
                9
            )
            .len(),
            1
        );
        assert!(crop_squares(
            Square {
                x: 0,
                y: 0,
                side: 63
            },
            64,
            4
        )
        .is_empty());
        for n in 1..12 {
            let c = crop_squares(
                Square {
                    x: 0,
                    y: 0,
                    side: 300,
                },
                64,
                n,
            );
            assert_eq!(c.len(), n.min(16));
            for (i, a) in c.iter().enumerate() {
                assert!(a.x + 64 <= 300 && a.y + 64 <= 300);
                for b in &c[i + 1..] {
                    let apart =
                        a.x + 64 <= b.x || b.x + 64 <= a.x || a.y + 64 <= b.y || b.y + 64 <= a.y;
                    assert!(apart, "n {n}: {a:?} overlaps {b:?}");
                }
            }
        }
    }

    #[test]
    fn fusing_identical_crops_is_one_crop() {
        let spec: Vec<f32> = (0..1550)
            .map(|i| (i as f32 * 0.37).sin() * 0.3 + 0.4)
            .collect();
        let probs = [0.1f32, 0.7, 0.2];
        let one = CropOutput {
            spectrum: &spec,
            probabilities: Some(&probs),
            friction: Some(0.587),
            ood: Some(-1.3),
        };
        let f1 = fuse(std::slice::from_ref(&one));
        for n in [2, 3, 4, 7] {
            let fused = fuse(&vec![one.clone(); n]);
            assert_eq!(fused.spectrum, spec);
            assert_eq!(fused.probabilities.as_deref(), Some(&probs[..]));
            assert_eq!(fused.friction, Some(0.587));
            assert_eq!(fused.ood, Some(-1.3));
            assert_eq!(fused.label, Some(1));
            assert_eq!(fused.agreement, Some(1.0));
            assert_eq!(fused.friction_std, Some(0.0));
            assert_eq!(Fused { crops: 1, ..fused }, f1);
        }
    }

    #[test]
    fn fusion_means_and_spreads() {
        let (s1, s2) = (vec![0.0f32; 4], vec![1.0f32; 4]);
        let (p1, p2) = ([0.9f32, 0.1], [0.2f32, 0.8]);
        let f = fuse(&[
            CropOutput {
                spectrum: &s1,
                probabilities: Some(&p1),
                friction: Some(0.2),
                ood: None,
            },
            CropOutput {
                spectrum: &s2,
                probabilities: Some(&p2),
                friction: Some(0.6),
                ood: None,
            },
        ]);
        assert_eq!(f.spectrum, vec![0.5; 4]);
        assert_eq!(f.label, Some(0)); // mean 0.55 vs 0.45
        assert_eq!(f.agreement, Some(0.5));
        assert!((f.friction.unwrap() - 0.4).abs() < 1e-6);
        assert!((f.friction_std.unwrap() - 0.2).abs() < 1e-6);
        assert_eq!(f.ood, None);
    }
}
