//! SLIC superpixels (Achanta et al., "SLIC Superpixels Compared to State-of-the-Art
//! Superpixel Methods", TPAMI 2012): k-means in (Lab, x, y) with each centre searching only
//! a window around itself, then a connectivity pass that hands fragments smaller than
//! `min_size_factor` × the mean superpixel to a neighbour.
//!
//! Same seeding, distance and connectivity rule as scikit-image's `slic` (the tests compare
//! boundaries with it); one deliberate difference: each centre searches ±S (the paper's 2S ×
//! 2S window) rather than scikit-image's ±2S, a quarter of the work for boundaries that agree
//! to within a pixel or two.

use super::colour::Planes;

/// SLIC parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct SlicParams {
    /// Approximate number of superpixels (on the working image).
    pub n_segments: usize,
    /// Weight of space against colour: larger is squarer superpixels (scikit-image's
    /// `compactness`; Lab units).
    pub compactness: f32,
    /// k-means iterations.
    pub iterations: usize,
    /// Connected fragments smaller than this fraction of the mean superpixel size join a
    /// neighbour.
    pub min_size_factor: f32,
}

impl Default for SlicParams {
    fn default() -> Self {
        SlicParams {
            n_segments: 200,
            compactness: 10.0,
            iterations: 10,
            min_size_factor: 0.5,
        }
    }
}

/// Grid step and first offset as scikit-image's `regular_grid` chooses them for a 2-D image.
fn grid(w: usize, h: usize, n: usize) -> (usize, usize) {
    let s = ((w * h) as f64 / n.max(1) as f64).sqrt();
    if s < 1.0 {
        return (1, 0);
    }
    let step = (s.round() as usize).max(1);
    ((step), (s / 2.0).floor() as usize)
}

/// Superpixel labels of `lab` (row-major, `0..count`) and their count.
pub(crate) fn slic(lab: &Planes, p: &SlicParams) -> (Vec<u32>, usize) {
    let (w, h) = (lab.w, lab.h);
    let (step, start) = grid(w, h, p.n_segments);
    // centres: [y, x, L, a, b]
    let mut centres: Vec<[f32; 5]> = Vec::new();
    for y in (start..h).step_by(step) {
        for x in (start..w).step_by(step) {
            let i = y * w + x;
            centres.push([y as f32, x as f32, lab.c[0][i], lab.c[1][i], lab.c[2][i]]);
        }
    }
    if centres.is_empty() {
        centres.push([0.0, 0.0, lab.c[0][0], lab.c[1][0], lab.c[2][0]]);
    }
    let spatial = 1.0 / (step * step) as f32;
    let inv_m2 = 1.0 / (p.compactness * p.compactness).max(1e-12);
    let mut labels = vec![0u32; w * h];
    let mut dist = vec![f32::MAX; w * h];
    let mut sums = vec![[0f64; 6]; centres.len()];
    let r = step as isize;
    for _ in 0..p.iterations.max(1) {
        dist.iter_mut().for_each(|d| *d = f32::MAX);
        for (k, c) in centres.iter().enumerate() {
            let (cy, cx) = (c[0], c[1]);
            let y0 = (cy as isize - r).max(0) as usize;
            let y1 = ((cy as isize + r + 1).max(0) as usize).min(h);
            let x0 = (cx as isize - r).max(0) as usize;
            let x1 = ((cx as isize + r + 1).max(0) as usize).min(w);
            for y in y0..y1 {
                let dy = cy - y as f32;
                let dyy = dy * dy * spatial;
                let row = y * w;
                let (l, a, b) = (
                    &lab.c[0][row + x0..row + x1],
                    &lab.c[1][row + x0..row + x1],
                    &lab.c[2][row + x0..row + x1],
                );
                let d = &mut dist[row + x0..row + x1];
                let lb = &mut labels[row + x0..row + x1];
                for j in 0..d.len() {
                    let dx = cx - (x0 + j) as f32;
                    let (t0, t1, t2) = (l[j] - c[2], a[j] - c[3], b[j] - c[4]);
                    let dd = dyy + dx * dx * spatial + (t0 * t0 + t1 * t1 + t2 * t2) * inv_m2;
                    if dd < d[j] {
                        d[j] = dd;
                        lb[j] = k as u32;
                    }
                }
            }
        }
        sums.iter_mut().for_each(|s| *s = [0.0; 6]);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let s = &mut sums[labels[i] as usize];
                s[0] += y as f64;
                s[1] += x as f64;
                s[2] += lab.c[0][i] as f64;
                s[3] += lab.c[1][i] as f64;
                s[4] += lab.c[2][i] as f64;
                s[5] += 1.0;
            }
        }
        for (c, s) in centres.iter_mut().zip(&sums) {
            if s[5] > 0.0 {
                for k in 0..5 {
                    c[k] = (s[k] / s[5]) as f32;
                }
            }
        }
    }
    let min_size = (p.min_size_factor as f64 * (w * h) as f64 / centres.len() as f64) as usize;
    enforce_connectivity(&labels, w, h, min_size)
}

/// Relabels 4-connected components in raster order; a component smaller than `min_size`
/// takes the label of a component it touches that was labelled before it.
pub(crate) fn enforce_connectivity(
    labels: &[u32],
    w: usize,
    h: usize,
    min_size: usize,
) -> (Vec<u32>, usize) {
    const UNSET: u32 = u32::MAX;
    let mut out = vec![UNSET; w * h];
    let mut next = 0u32;
    let mut queue: Vec<usize> = Vec::new();
    for start in 0..w * h {
        if out[start] != UNSET {
            continue;
        }
        let label = labels[start];
        out[start] = next;
        queue.clear();
        queue.push(start);
        let mut adjacent = None;
        let mut head = 0;
        while head < queue.len() {
            let i = queue[head];
            head += 1;
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if out[j] == UNSET && labels[j] == label {
                    out[j] = next;
                    queue.push(j);
                } else if out[j] != UNSET && out[j] != next && adjacent.is_none() {
                    adjacent = Some(out[j]);
                }
            };
            if x + 1 < w {
                visit(i + 1);
            }
            if x > 0 {
                visit(i - 1);
            }
            if y + 1 < h {
                visit(i + w);
            }
            if y > 0 {
                visit(i - w);
            }
        }
        match adjacent {
            Some(a) if queue.len() < min_size => {
                for &i in &queue {
                    out[i] = a;
                }
            }
            _ => next += 1,
        }
    }
    (out, next as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_matches_regular_grid() {
        // scikit-image: regular_grid((1, 20, 40), 32) → slice(2, None, 5)
        assert_eq!(grid(40, 20, 32), (5, 2));
        // regular_grid((1, 360, 640), 200): s = 33.94 → step 34, start 16
        assert_eq!(grid(640, 360, 200), (34, 16));
    }

    #[test]
    fn two_flat_halves_give_superpixels_that_never_straddle_the_edge() {
        let (w, h) = (60, 40);
        let mut c = [vec![0f32; w * h], vec![0f32; w * h], vec![0f32; w * h]];
        for y in 0..h {
            for x in 0..w {
                c[0][y * w + x] = if x < 25 { 30.0 } else { 70.0 };
            }
        }
        let lab = Planes { w, h, c };
        let (labels, n) = slic(
            &lab,
            &SlicParams {
                n_segments: 24,
                ..SlicParams::default()
            },
        );
        assert!(n >= 2);
        for y in 0..h {
            for x in 0..w {
                let l = labels[y * w + x];
                let other = (0..h)
                    .any(|yy| (0..w).any(|xx| labels[yy * w + xx] == l && ((xx < 25) != (x < 25))));
                assert!(!other, "superpixel {l} straddles the edge");
            }
        }
    }

    #[test]
    fn small_fragments_join_a_neighbour() {
        // a 1-pixel island of label 5 inside label 1
        let mut l = vec![1u32; 25];
        l[12] = 5;
        let (out, n) = enforce_connectivity(&l, 5, 5, 2);
        assert_eq!(n, 1);
        assert!(out.iter().all(|&v| v == 0));
        let (_, n) = enforce_connectivity(&l, 5, 5, 1);
        assert_eq!(n, 2);
    }
}
