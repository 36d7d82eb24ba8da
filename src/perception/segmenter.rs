//! The built-in segmenters, needing no weights: SLIC superpixels or Felzenszwalb–Huttenlocher
//! components on a working image of bounded size ([`super::colour`]), then neighbours of
//! similar mean colour merged until no adjacent pair is closer than `merge_delta_e` (CIE76
//! ΔE in Lab) and at most `max_segments` remain — the segment count is the network's budget
//! for the frame.
//!
//! Merging is greedy agglomeration on the region adjacency graph: the closest adjacent pair
//! (by the distance of their mean Lab colours) merges first, the merged region's mean is the
//! pixel-weighted mean, and its distances to its neighbours are recomputed.

use super::colour::{self, Planes};
use super::felzenszwalb::{felzenszwalb, FelzenszwalbParams};
use super::segments::Segmentation;
use super::slic::{slic, SlicParams};
use crate::error::{Error, Result};
use crate::preprocess::Rgb8;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet};

/// Which built-in segmenter and its parameters.
#[derive(Clone, Debug, PartialEq)]
pub enum Method {
    /// SLIC superpixels.
    Slic(SlicParams),
    /// Felzenszwalb–Huttenlocher graph segmentation.
    Felzenszwalb(FelzenszwalbParams),
}

/// Options of [`segment`].
#[derive(Clone, Debug, PartialEq)]
pub struct SegmenterOptions {
    /// The first stage.
    pub method: Method,
    /// Adjacent regions whose mean colours are closer than this (ΔE, Lab) merge (`0`: no
    /// colour merging).
    pub merge_delta_e: f32,
    /// Merging goes on past `merge_delta_e` until at most this many segments remain.
    pub max_segments: usize,
    /// The long side of the working image (pixels; `0`: the full frame).
    pub work_side: usize,
}

impl Default for SegmenterOptions {
    fn default() -> Self {
        SegmenterOptions {
            method: Method::Slic(SlicParams::default()),
            merge_delta_e: 4.0,
            max_segments: 32,
            work_side: 640,
        }
    }
}

/// Segments `img` with the built-in segmenter: labels at working size, merged, scaled back to
/// the frame. Segment ids are numbered in raster order of their first pixel.
pub fn segment(img: &Rgb8, o: &SegmenterOptions) -> Result<Segmentation> {
    if o.max_segments == 0 {
        return Err(Error::Input("max segments must be at least 1".into()));
    }
    if !(o.merge_delta_e.is_finite() && o.merge_delta_e >= 0.0) {
        return Err(Error::Input(format!(
            "merge ΔE must be finite and ≥ 0 (got {})",
            o.merge_delta_e
        )));
    }
    let work = colour::work_image(
        img,
        colour::shrink_factor(img.width, img.height, o.work_side),
    );
    let (labels, n) = match &o.method {
        Method::Slic(p) => {
            if p.n_segments == 0 || !(p.compactness.is_finite() && p.compactness > 0.0) {
                return Err(Error::Input(format!(
                    "SLIC needs n_segments ≥ 1 and a finite compactness > 0 (got {}, {})",
                    p.n_segments, p.compactness
                )));
            }
            slic(&work.lab, p)
        }
        Method::Felzenszwalb(p) => {
            if !(p.scale.is_finite() && p.scale > 0.0 && p.sigma.is_finite() && p.sigma >= 0.0) {
                return Err(Error::Input(format!(
                    "Felzenszwalb needs a finite scale > 0 and sigma ≥ 0 (got {}, {})",
                    p.scale, p.sigma
                )));
            }
            felzenszwalb(&work.rgb, p)
        }
    };
    let (labels, _) = merge_regions(&work.lab, &labels, n, o.merge_delta_e, o.max_segments);
    Ok(upscale(
        &labels,
        work.lab.w,
        img.width,
        img.height,
        work.factor,
    ))
}

/// First-stage labels only (no merging), at working size; for tests against scikit-image.
#[doc(hidden)]
pub fn first_stage(img: &Rgb8, method: &Method) -> (Vec<u32>, usize) {
    let work = colour::work_image(img, 1);
    match method {
        Method::Slic(p) => slic(&work.lab, p),
        Method::Felzenszwalb(p) => felzenszwalb(&work.rgb, p),
    }
}

fn upscale(labels: &[u32], sw: usize, w: usize, h: usize, f: usize) -> Segmentation {
    let mut ids = Vec::with_capacity(w * h);
    for y in 0..h {
        let row = &labels[(y / f) * sw..(y / f + 1) * sw];
        ids.extend((0..w).map(|x| row[x / f]));
    }
    Segmentation::from_ids(w, h, ids)
}

#[derive(PartialEq)]
struct Pair {
    d: f32,
    a: u32,
    b: u32,
    va: u32,
    vb: u32,
}
impl Eq for Pair {}
impl PartialOrd for Pair {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pair {
    fn cmp(&self, o: &Self) -> Ordering {
        // min-heap on distance, ties by ids (deterministic)
        o.d.total_cmp(&self.d)
            .then_with(|| o.a.cmp(&self.a))
            .then_with(|| o.b.cmp(&self.b))
    }
}

/// Greedy merging of adjacent regions (4-connectivity) by mean-Lab distance: while the
/// closest pair is under `delta_e`, or more than `max_segments` regions remain. Returns
/// labels renumbered `0..count` in raster order, and the count.
pub(crate) fn merge_regions(
    lab: &Planes,
    labels: &[u32],
    n: usize,
    delta_e: f32,
    max_segments: usize,
) -> (Vec<u32>, usize) {
    let (w, h) = (lab.w, lab.h);
    let mut sum = vec![[0f64; 3]; n];
    let mut cnt = vec![0f64; n];
    for (i, &l) in labels.iter().enumerate() {
        for k in 0..3 {
            sum[l as usize][k] += lab.c[k][i] as f64;
        }
        cnt[l as usize] += 1.0;
    }
    let mut adj: Vec<HashSet<u32>> = vec![HashSet::new(); n];
    for y in 0..h {
        for x in 0..w {
            let a = labels[y * w + x];
            for b in [
                (x + 1 < w).then(|| labels[y * w + x + 1]),
                (y + 1 < h).then(|| labels[(y + 1) * w + x]),
            ]
            .into_iter()
            .flatten()
            {
                if a != b {
                    adj[a as usize].insert(b);
                    adj[b as usize].insert(a);
                }
            }
        }
    }
    let dist = |sum: &[[f64; 3]], cnt: &[f64], a: u32, b: u32| -> f32 {
        let (a, b) = (a as usize, b as usize);
        let mut s = 0.0;
        for k in 0..3 {
            let t = sum[a][k] / cnt[a].max(1.0) - sum[b][k] / cnt[b].max(1.0);
            s += t * t;
        }
        s.sqrt() as f32
    };
    let mut version = vec![0u32; n];
    let mut alive = vec![true; n];
    let mut into: Vec<u32> = (0..n as u32).collect();
    let mut heap = BinaryHeap::new();
    for a in 0..n as u32 {
        for &b in &adj[a as usize] {
            if a < b {
                heap.push(Pair {
                    d: dist(&sum, &cnt, a, b),
                    a,
                    b,
                    va: 0,
                    vb: 0,
                });
            }
        }
    }
    let mut count = n;
    while let Some(p) = heap.pop() {
        if !alive[p.a as usize]
            || !alive[p.b as usize]
            || version[p.a as usize] != p.va
            || version[p.b as usize] != p.vb
        {
            continue;
        }
        if p.d >= delta_e && count <= max_segments {
            break;
        }
        // merge b into a
        let (a, b) = (p.a as usize, p.b as usize);
        for k in 0..3 {
            sum[a][k] += sum[b][k];
        }
        cnt[a] += cnt[b];
        alive[b] = false;
        into[b] = p.a;
        version[a] += 1;
        let nb: Vec<u32> = std::mem::take(&mut adj[b]).into_iter().collect();
        for c in nb {
            adj[c as usize].remove(&p.b);
            if c != p.a {
                adj[c as usize].insert(p.a);
                adj[a].insert(c);
            }
        }
        adj[a].remove(&p.b);
        let neighbours: Vec<u32> = adj[a].iter().copied().collect();
        for c in neighbours {
            let (x, y) = if p.a < c { (p.a, c) } else { (c, p.a) };
            heap.push(Pair {
                d: dist(&sum, &cnt, x, y),
                a: x,
                b: y,
                va: version[x as usize],
                vb: version[y as usize],
            });
        }
        count -= 1;
    }
    // resolve merge chains, renumber in raster order
    let root = |mut r: u32| {
        while into[r as usize] != r {
            r = into[r as usize];
        }
        r
    };
    let mut id = vec![u32::MAX; n];
    let mut next = 0u32;
    let out = labels
        .iter()
        .map(|&l| {
            let r = root(l) as usize;
            if id[r] == u32::MAX {
                id[r] = next;
                next += 1;
            }
            id[r]
        })
        .collect();
    (out, next as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four flat quadrants with a little noise: SLIC gives many superpixels; merging by colour
    /// leaves exactly the four quadrants.
    #[test]
    fn merging_recovers_flat_regions_and_respects_the_budget() {
        let (w, h) = (160, 120);
        let cols = [
            [200u8, 40, 40],
            [40, 180, 40],
            [40, 40, 200],
            [220, 220, 60],
        ];
        let data: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                let (x, y) = (i % w, i / w);
                let q = (x >= w / 2) as usize + 2 * (y >= h / 2) as usize;
                let n = (crate::rng::hash4(1, x as u32, y as u32, 0) % 7) as u8;
                cols[q].map(|c| c.saturating_add(n))
            })
            .collect();
        let img = Rgb8::new(w, h, data).unwrap();
        let o = SegmenterOptions {
            method: Method::Slic(SlicParams {
                n_segments: 48,
                ..SlicParams::default()
            }),
            work_side: 0,
            ..SegmenterOptions::default()
        };
        let seg = segment(&img, &o).unwrap();
        assert_eq!(seg.count(), 4);
        for (x, y, q) in [(10, 10, 0), (150, 10, 1), (10, 110, 2), (150, 110, 3)] {
            assert_eq!(seg.id(x, y), q);
        }
        // a budget of 2 merges on past the colour threshold
        let seg = segment(
            &img,
            &SegmenterOptions {
                max_segments: 2,
                ..o.clone()
            },
        )
        .unwrap();
        assert_eq!(seg.count(), 2);
        // Felzenszwalb then merging finds the same four, at half working size too
        let f = SegmenterOptions {
            method: Method::Felzenszwalb(FelzenszwalbParams {
                sigma: 0.0,
                ..FelzenszwalbParams::default()
            }),
            work_side: 80,
            ..o
        };
        let seg = segment(&img, &f).unwrap();
        assert_eq!(seg.count(), 4);
        assert_eq!((seg.width(), seg.height()), (w, h));
        assert_ne!(seg.id(10, 10), seg.id(150, 110));
    }
}
