//! Segments of an image and the largest axis-aligned square inside each (the paper's SAM
//! masks → largest square → network patch).
//!
//! A [`Segmentation`] is a per-pixel segment id. It comes from masks (an index PNG where each
//! distinct pixel value is one segment, or a folder of binary PNGs as SAM's automatic mask
//! generator writes them), from the built-in segmenters ([`super::segmenter`]) or from a
//! regular grid.

use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;

/// The id of pixels that belong to no segment.
pub const NONE: u32 = u32::MAX;

/// A per-pixel segment id, row-major from the image's top-left pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Segmentation {
    width: usize,
    height: usize,
    ids: Vec<u32>,
    count: usize,
    /// The mask value each segment id came from (the id itself for grids).
    values: Vec<u32>,
}

/// An axis-aligned square in pixel coordinates (top-left corner and side).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Square {
    /// Left column.
    pub x: usize,
    /// Top row.
    pub y: usize,
    /// Side in pixels.
    pub side: usize,
}

impl Segmentation {
    /// Cells of `cell × cell` pixels tiling a `width × height` image; the last row and
    /// column of cells take what is left over.
    pub fn grid(width: usize, height: usize, cell: usize) -> Result<Self> {
        if cell == 0 || width == 0 || height == 0 {
            return Err(Error::Input(format!(
                "grid segmentation of a {width}×{height} image with {cell} px cells"
            )));
        }
        let (nx, ny) = (width.div_ceil(cell), height.div_ceil(cell));
        let ids = (0..height)
            .flat_map(|y| (0..width).map(move |x| ((y / cell) * nx + x / cell) as u32))
            .collect();
        Ok(Segmentation {
            width,
            height,
            ids,
            count: nx * ny,
            values: (0..(nx * ny) as u32).collect(),
        })
    }

    /// Segments from dense per-pixel ids `0..count` (or [`NONE`]), as a segmenter makes
    /// them; each segment's "mask value" is its id.
    ///
    /// # Panics
    /// If `ids` does not hold one id per pixel (a programming error, not an input error).
    pub fn from_ids(width: usize, height: usize, ids: Vec<u32>) -> Self {
        assert_eq!(ids.len(), width * height, "one id per pixel");
        let count = ids
            .iter()
            .filter(|&&i| i != NONE)
            .map(|&i| i as usize + 1)
            .max()
            .unwrap_or(0);
        Segmentation {
            width,
            height,
            ids,
            count,
            values: (0..count as u32).collect(),
        }
    }

    /// Pixels on a segment boundary: those whose right or lower neighbour is in another
    /// segment (row-major, one flag per pixel).
    pub fn boundaries(&self) -> Vec<bool> {
        let (w, h) = (self.width, self.height);
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                (x + 1 < w && self.ids[i] != self.ids[i + 1])
                    || (y + 1 < h && self.ids[i] != self.ids[i + w])
            })
            .collect()
    }

    /// Segments from per-pixel mask values: each distinct value is a segment (numbered in
    /// increasing value order); pixels equal to `background` belong to none.
    pub fn from_values(
        width: usize,
        height: usize,
        values: &[u32],
        background: Option<u32>,
    ) -> Result<Self> {
        if width == 0 || height == 0 || values.len() != width * height {
            return Err(Error::Input(format!(
                "mask of {} values does not match {width}×{height}",
                values.len()
            )));
        }
        let mut map = BTreeMap::new();
        for &v in values {
            if Some(v) != background {
                map.insert(v, 0u32);
            }
        }
        for (i, id) in map.values_mut().enumerate() {
            *id = i as u32;
        }
        let ids = values
            .iter()
            .map(|v| map.get(v).copied().unwrap_or(NONE))
            .collect();
        Ok(Segmentation {
            width,
            height,
            ids,
            count: map.len(),
            values: map.keys().copied().collect(),
        })
    }

    /// Reads a mask image (8- or 16-bit grey, or RGB with value `r<<16 | g<<8 | b`), with the
    /// same size limits as patches ([`crate::preprocess::decode_checked`]).
    pub fn load(path: &Path, background: Option<u32>) -> Result<Self> {
        let err = |m: String| Error::Image {
            path: path.to_path_buf(),
            msg: m,
        };
        let img = crate::preprocess::decode_checked_limited(path, &crate::io::MASK)?;
        let (w, h) = (img.width() as usize, img.height() as usize);
        let values: Vec<u32> = match &img {
            image::DynamicImage::ImageLuma8(g) => g.pixels().map(|p| p.0[0] as u32).collect(),
            image::DynamicImage::ImageLuma16(g) => g.pixels().map(|p| p.0[0] as u32).collect(),
            image::DynamicImage::ImageRgb8(_) | image::DynamicImage::ImageRgba8(_) => img
                .to_rgb8()
                .pixels()
                .map(|p| (p.0[0] as u32) << 16 | (p.0[1] as u32) << 8 | p.0[2] as u32)
                .collect(),
            other => {
                return Err(err(format!(
                    "mask colour type {:?} not supported (use 8/16-bit grey or RGB)",
                    other.color()
                )))
            }
        };
        Self::from_values(w, h, &values, background)
    }

    /// Reads SAM-style masks: a folder of binary PNGs (one segment each, non-zero pixels in
    /// it, as SAM's automatic mask generator writes them), or one index image
    /// ([`Segmentation::load`]). Where folder masks overlap, the smaller mask wins (the more
    /// specific region); each segment's mask value is its file's index in name order. An
    /// empty mask, or one whose size differs from the first, is an error naming the file.
    pub fn load_masks(path: &Path, background: Option<u32>) -> Result<Self> {
        if !path.is_dir() {
            return Self::load(path, background);
        }
        let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(path)
            .map_err(|e| Error::io(path, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(Error::Input(format!(
                "mask folder {} has no .png masks",
                path.display()
            )));
        }
        if files.len() >= u16::MAX as usize {
            return Err(Error::Input(format!(
                "mask folder {}: {} masks, at most {}",
                path.display(),
                files.len(),
                u16::MAX - 1
            )));
        }
        let mut masks: Vec<(usize, Vec<u32>)> = Vec::with_capacity(files.len());
        let mut size = None;
        for (k, f) in files.iter().enumerate() {
            let img = crate::preprocess::decode_checked(f)?.into_luma8();
            let dims = img.dimensions();
            if *size.get_or_insert(dims) != dims {
                return Err(Error::Image {
                    path: f.clone(),
                    msg: format!(
                        "mask is {}×{} but the first mask is {}×{}",
                        dims.0,
                        dims.1,
                        size.unwrap().0,
                        size.unwrap().1
                    ),
                });
            }
            let on: Vec<u32> = img
                .as_raw()
                .iter()
                .enumerate()
                .filter(|(_, &v)| v != 0)
                .map(|(i, _)| i as u32)
                .collect();
            if on.is_empty() {
                return Err(Error::Image {
                    path: f.clone(),
                    msg: "mask is empty (no non-zero pixel)".into(),
                });
            }
            masks.push((k, on));
        }
        let (w, h) = size.expect("at least one mask");
        let (w, h) = (w as usize, h as usize);
        // larger masks first, so smaller ones paint over them
        masks.sort_by_key(|(k, on)| (std::cmp::Reverse(on.len()), *k));
        let mut values = vec![u32::MAX; w * h];
        for (k, on) in &masks {
            for &i in on {
                values[i as usize] = *k as u32;
            }
        }
        Self::from_values(w, h, &values, Some(u32::MAX))
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of segments.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The segment of pixel (x, y), or [`NONE`].
    pub fn id(&self, x: usize, y: usize) -> u32 {
        self.ids[y * self.width + x]
    }

    /// Per-pixel ids, row-major.
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// The mask value segment `id` came from.
    pub fn value(&self, id: usize) -> u32 {
        self.values[id]
    }

    /// Pixels per segment.
    pub fn areas(&self) -> Vec<usize> {
        let mut a = vec![0usize; self.count];
        for &i in &self.ids {
            if i != NONE {
                a[i as usize] += 1;
            }
        }
        a
    }

    /// The largest axis-aligned square of pixels all in the segment, for every segment
    /// (`None` for a segment with no pixels). One pass of the classic dynamic programme:
    /// `side(x, y) = 1 + min(side(x−1, y), side(x, y−1), side(x−1, y−1))` when those three
    /// neighbours are in the same segment. Ties go to the first square in raster order of
    /// its bottom-right corner, so the result is deterministic.
    pub fn largest_squares(&self) -> Vec<Option<Square>> {
        let (w, h) = (self.width, self.height);
        let mut best: Vec<Option<Square>> = vec![None; self.count];
        let mut prev = vec![0usize; w];
        let mut cur = vec![0usize; w];
        for y in 0..h {
            for x in 0..w {
                let id = self.ids[y * w + x];
                if id == NONE {
                    cur[x] = 0;
                    continue;
                }
                let same = |xx: usize, yy: usize| self.ids[yy * w + xx] == id;
                cur[x] = if x > 0 && y > 0 && same(x - 1, y) && same(x, y - 1) && same(x - 1, y - 1)
                {
                    1 + cur[x - 1].min(prev[x]).min(prev[x - 1])
                } else {
                    1
                };
                let s = cur[x];
                let b = &mut best[id as usize];
                if b.is_none_or(|b| s > b.side) {
                    *b = Some(Square {
                        x: x + 1 - s,
                        y: y + 1 - s,
                        side: s,
                    });
                }
            }
            std::mem::swap(&mut prev, &mut cur);
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: the largest square fully inside segment `id`.
    fn brute(seg: &Segmentation, id: u32) -> usize {
        let mut best = 0;
        for y in 0..seg.height() {
            for x in 0..seg.width() {
                for s in 1..=seg.width().min(seg.height()) {
                    if x + s > seg.width() || y + s > seg.height() {
                        break;
                    }
                    let all = (y..y + s).all(|yy| (x..x + s).all(|xx| seg.id(xx, yy) == id));
                    if all {
                        best = best.max(s);
                    } else {
                        break;
                    }
                }
            }
        }
        best
    }

    #[test]
    fn squares_match_brute_force_on_random_masks() {
        for seed in 0..20u32 {
            let (w, h) = (17 + seed as usize % 5, 13 + seed as usize % 7);
            // blobs: a value per 4×4 block with a few random flips, so segments are ragged
            let vals: Vec<u32> = (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let r = crate::rng::hash4(seed, x as u32, y as u32, 0);
                    if r.is_multiple_of(9) {
                        r % 3
                    } else {
                        ((x / 4 + y / 5) % 3) as u32
                    }
                })
                .collect();
            let seg = Segmentation::from_values(w, h, &vals, Some(2)).unwrap();
            let sq = seg.largest_squares();
            for id in 0..seg.count() as u32 {
                let s = sq[id as usize].unwrap();
                assert_eq!(s.side, brute(&seg, id), "seed {seed} id {id}");
                for yy in s.y..s.y + s.side {
                    for xx in s.x..s.x + s.side {
                        assert_eq!(seg.id(xx, yy), id);
                    }
                }
            }
        }
    }

    #[test]
    fn grid_cells_and_their_squares() {
        let seg = Segmentation::grid(10, 7, 4).unwrap();
        assert_eq!(seg.count(), 3 * 2);
        assert_eq!(seg.id(9, 6), 5);
        let sq = seg.largest_squares();
        assert_eq!(
            sq[0],
            Some(Square {
                x: 0,
                y: 0,
                side: 4
            })
        );
        assert_eq!(sq[2].unwrap().side, 2); // the 2-wide last column
        assert_eq!(sq[5].unwrap().side, 2); // 2 × 3 corner cell
        assert!(Segmentation::grid(10, 7, 0).is_err());
    }

    #[test]
    fn background_is_no_segment_and_values_are_kept() {
        let seg = Segmentation::from_values(3, 1, &[0, 7, 9], Some(0)).unwrap();
        assert_eq!(seg.count(), 2);
        assert_eq!(seg.id(0, 0), NONE);
        assert_eq!((seg.value(0), seg.value(1)), (7, 9));
        assert_eq!(seg.areas(), vec![1, 1]);
        assert!(Segmentation::from_values(3, 2, &[0, 1, 2], None).is_err());
    }
}
