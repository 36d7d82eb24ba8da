//! Felzenszwalb–Huttenlocher graph segmentation ("Efficient Graph-Based Image Segmentation",
//! IJCV 2004), as scikit-image's `felzenszwalb` does it: Gaussian smoothing, an 8-connected
//! grid graph weighted by the RGB distance, edges in increasing weight, two components merged
//! when the edge is lighter than both components' internal difference + `scale / size`, then
//! a pass that merges components smaller than `min_size` along the lightest edges.
//!
//! Edges are ordered by a counting sort on weights quantised to 1/32 of a grey level (a
//! comparison sort costs several times more); the merge tests use the exact weights.

use super::colour::Planes;

/// Felzenszwalb–Huttenlocher parameters (working-image pixels, 0–255 intensities).
#[derive(Clone, Debug, PartialEq)]
pub struct FelzenszwalbParams {
    /// Observation scale k: larger gives larger components (scikit-image's `scale`).
    pub scale: f32,
    /// Standard deviation of the Gaussian smoothing (pixels).
    pub sigma: f32,
    /// Components smaller than this (pixels) are merged into a neighbour.
    pub min_size: usize,
}

impl Default for FelzenszwalbParams {
    fn default() -> Self {
        FelzenszwalbParams {
            scale: 300.0,
            sigma: 0.8,
            min_size: 100,
        }
    }
}

/// Separable Gaussian blur with scipy's `gaussian_filter` conventions: radius
/// `round(4σ)`, boundary mode `reflect` (d c b a | a b c d).
pub(crate) fn gaussian_blur(p: &Planes, sigma: f32) -> Planes {
    if sigma <= 0.0 {
        return p.clone();
    }
    let r = (4.0 * sigma + 0.5) as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-0.5 * (i * i) as f32 / (sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    let (w, h) = (p.w as isize, p.h as isize);
    let reflect = |i: isize, n: isize| -> usize {
        // period 2n: 0..n forward, n..2n mirrored
        let m = i.rem_euclid(2 * n);
        (if m < n { m } else { 2 * n - 1 - m }) as usize
    };
    let mut out = p.clone();
    let mut tmp = vec![0f32; p.w * p.h];
    for c in 0..3 {
        let src = &p.c[c];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for (j, kv) in k.iter().enumerate() {
                    let xx = reflect(x + j as isize - r, w);
                    acc += kv * src[(y * w) as usize + xx];
                }
                tmp[(y * w + x) as usize] = acc;
            }
        }
        let dst = &mut out.c[c];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for (j, kv) in k.iter().enumerate() {
                    let yy = reflect(y + j as isize - r, h);
                    acc += kv * tmp[yy * p.w + x as usize];
                }
                dst[(y * w + x) as usize] = acc;
            }
        }
    }
    out
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[i as usize];
        parent[i as usize] = parent[p as usize];
        i = p;
    }
    i
}

/// Component labels of `rgb` (row-major, `0..count`) and their count.
pub(crate) fn felzenszwalb(rgb: &Planes, p: &FelzenszwalbParams) -> (Vec<u32>, usize) {
    let img = gaussian_blur(rgb, p.sigma);
    let (w, h) = (img.w, img.h);
    let n = w * h;
    // edge e = 4 * pixel + direction: right, down, down-right, up-right
    let other = |i: usize, d: usize| -> Option<usize> {
        let (x, y) = (i % w, i / w);
        match d {
            0 if x + 1 < w => Some(i + 1),
            1 if y + 1 < h => Some(i + w),
            2 if x + 1 < w && y + 1 < h => Some(i + w + 1),
            3 if x + 1 < w && y > 0 => Some(i + 1 - w),
            _ => None,
        }
    };
    let mut weight = vec![f32::NAN; 4 * n];
    for i in 0..n {
        for d in 0..4 {
            if let Some(j) = other(i, d) {
                let mut s = 0.0;
                for c in 0..3 {
                    let t = img.c[c][i] - img.c[c][j];
                    s += t * t;
                }
                weight[4 * i + d] = s.sqrt();
            }
        }
    }
    const Q: f32 = 32.0;
    let bins = (443.0 * Q) as usize + 2;
    let mut count = vec![0u32; bins + 1];
    for &wt in &weight {
        if !wt.is_nan() {
            count[(wt * Q) as usize + 1] += 1;
        }
    }
    for b in 1..=bins {
        count[b] += count[b - 1];
    }
    let total = count[bins] as usize;
    let mut order = vec![0u32; total];
    for (e, &wt) in weight.iter().enumerate() {
        if !wt.is_nan() {
            let b = (wt * Q) as usize;
            order[count[b] as usize] = e as u32;
            count[b] += 1;
        }
    }
    let mut parent: Vec<u32> = (0..n as u32).collect();
    let mut size = vec![1u32; n];
    let mut internal = vec![0f32; n];
    let ends = |e: u32| -> (u32, u32) {
        let (i, d) = (e as usize / 4, e as usize % 4);
        (i as u32, other(i, d).expect("edge exists") as u32)
    };
    for &e in &order {
        let (a, b) = ends(e);
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra == rb {
            continue;
        }
        let wt = weight[e as usize];
        let ta = internal[ra as usize] + p.scale / size[ra as usize] as f32;
        let tb = internal[rb as usize] + p.scale / size[rb as usize] as f32;
        if wt < ta.min(tb) {
            let (keep, gone) = if size[ra as usize] >= size[rb as usize] {
                (ra, rb)
            } else {
                (rb, ra)
            };
            parent[gone as usize] = keep;
            size[keep as usize] += size[gone as usize];
            internal[keep as usize] = wt;
        }
    }
    for &e in &order {
        let (a, b) = ends(e);
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra != rb
            && ((size[ra as usize] as usize) < p.min_size
                || (size[rb as usize] as usize) < p.min_size)
        {
            let (keep, gone) = if size[ra as usize] >= size[rb as usize] {
                (ra, rb)
            } else {
                (rb, ra)
            };
            parent[gone as usize] = keep;
            size[keep as usize] += size[gone as usize];
        }
    }
    let mut id = vec![u32::MAX; n];
    let mut labels = vec![0u32; n];
    let mut next = 0u32;
    for i in 0..n {
        let r = find(&mut parent, i as u32) as usize;
        if id[r] == u32::MAX {
            id[r] = next;
            next += 1;
        }
        labels[i] = id[r];
    }
    (labels, next as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planes(w: usize, h: usize, f: impl Fn(usize, usize) -> [f32; 3]) -> Planes {
        let mut c = [vec![0f32; w * h], vec![0f32; w * h], vec![0f32; w * h]];
        for y in 0..h {
            for x in 0..w {
                let v = f(x, y);
                for k in 0..3 {
                    c[k][y * w + x] = v[k];
                }
            }
        }
        Planes { w, h, c }
    }

    #[test]
    fn blur_keeps_constants_and_mass() {
        let p = planes(9, 7, |x, y| {
            [
                5.0,
                (x + y) as f32,
                if x == 4 && y == 3 { 100.0 } else { 0.0 },
            ]
        });
        let b = gaussian_blur(&p, 0.8);
        assert!(b.c[0].iter().all(|v| (v - 5.0).abs() < 1e-4));
        // reflect mode keeps an interior impulse's mass
        let s: f32 = b.c[2].iter().sum();
        assert!((s - 100.0).abs() < 1e-2, "{s}");
    }

    /// Without smoothing, flat regions are one component each (smoothing would turn each step
    /// edge into a ramp of strips, components of their own at this scale).
    #[test]
    fn four_flat_quadrants_are_four_components() {
        let p = planes(40, 30, |x, y| match (x < 20, y < 15) {
            (true, true) => [200.0, 20.0, 20.0],
            (false, true) => [20.0, 200.0, 20.0],
            (true, false) => [20.0, 20.0, 200.0],
            (false, false) => [200.0, 200.0, 20.0],
        });
        let (l, n) = felzenszwalb(
            &p,
            &FelzenszwalbParams {
                scale: 100.0,
                sigma: 0.0,
                min_size: 10,
            },
        );
        assert_eq!(n, 4);
        assert_ne!(l[0], l[39]);
        assert_ne!(l[0], l[29 * 40]);
        assert_eq!(l[0], l[14 * 40 + 19]);
    }
}
