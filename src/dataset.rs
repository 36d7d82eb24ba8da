//! Datasets on disk and the engine's outputs over their rows.
//!
//! A dataset is a directory with `index.csv` (header with at least `file,class,split`, and
//! `mu` for friction; `file` relative to the directory or absolute; `split` is `train`,
//! `val` or `heldout`) and `spectra.f32`, little-endian f32 `[N, 1550]` in the rows' order
//! (`python/make_dataset.py` writes both; format in `data/README.md`). [`Dataset::open`]
//! checks it; [`predict`] runs the engine over rows, optionally on patches seen at another
//! scale ([`rescale_crop`]).

use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::model::config::BANDS;
use crate::preprocess::{load_image, Rgb8};
use std::path::{Path, PathBuf};

/// One row of `index.csv`.
#[derive(Clone, Debug)]
pub struct Sample {
    /// The patch image (resolved against the dataset directory).
    pub file: PathBuf,
    /// Class name.
    pub class: String,
    /// `train`, `val` or `heldout` (other values are kept as written).
    pub split: String,
    /// Friction coefficient, when the row has one.
    pub mu: Option<f32>,
}

/// A dataset directory: samples and their target spectra.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The directory.
    pub dir: PathBuf,
    /// Rows of `index.csv`.
    pub samples: Vec<Sample>,
    spectra: Vec<f32>,
}

/// Most rows a dataset's `index.csv` may have.
pub const MAX_ROWS: usize = 1 << 20;

fn ds_err(dir: &Path, msg: impl std::fmt::Display) -> Error {
    Error::Other(format!("dataset {}: {msg}", dir.display()))
}

/// Splits one CSV line (RFC 4180 quoting: `"a,b"`, `""` for a quote).
fn csv_fields(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

impl Dataset {
    /// Reads and checks `dir/index.csv` and `dir/spectra.f32`.
    pub fn open(dir: &Path) -> Result<Dataset> {
        let index = dir.join("index.csv");
        if !index.is_file() {
            return Err(ds_err(
                dir,
                "no index.csv (expected columns file,class,split,mu; see data/README.md)",
            ));
        }
        let text = crate::io::read_text_limited(&index, &crate::io::DATASET_INDEX)?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header = csv_fields(
            lines
                .next()
                .ok_or_else(|| ds_err(dir, "index.csv is empty"))?,
        );
        let col = |name: &str| header.iter().position(|h| h.trim() == name);
        let (fc, cc, sc) = match (col("file"), col("class"), col("split")) {
            (Some(f), Some(c), Some(s)) => (f, c, s),
            _ => {
                return Err(ds_err(
                    dir,
                    format!(
                        "index.csv header ({}) lacks file, class or split",
                        crate::error::quote_list(&header)
                    ),
                ))
            }
        };
        let mc = col("mu");
        let mut samples = Vec::new();
        for (n, line) in lines.enumerate() {
            if n >= MAX_ROWS {
                return Err(ds_err(
                    dir,
                    format!("index.csv has more than {MAX_ROWS} rows"),
                ));
            }
            let f = csv_fields(line);
            let get = |c: usize| {
                f.get(c).map(|s| s.trim().to_string()).ok_or_else(|| {
                    ds_err(
                        dir,
                        format!(
                            "index.csv row {} has {} fields, header has {}",
                            n + 2,
                            f.len(),
                            header.len()
                        ),
                    )
                })
            };
            let mu = match mc {
                Some(c) => {
                    let v = get(c)?;
                    if v.is_empty() {
                        None
                    } else {
                        let mu = v.parse::<f32>().map_err(|_| {
                            ds_err(
                                dir,
                                format!(
                                    "index.csv row {}: mu {} is not a number",
                                    n + 2,
                                    crate::error::quote(&v)
                                ),
                            )
                        })?;
                        if !(mu.is_finite() && mu >= 0.0) {
                            return Err(ds_err(
                                dir,
                                format!(
                                    "index.csv row {}: mu {mu} is not a finite number >= 0",
                                    n + 2
                                ),
                            ));
                        }
                        Some(mu)
                    }
                }
                None => None,
            };
            samples.push(Sample {
                file: dir.join(get(fc)?),
                class: get(cc)?,
                split: get(sc)?,
                mu,
            });
        }
        if samples.is_empty() {
            return Err(ds_err(dir, "index.csv has no rows"));
        }
        let sp = dir.join("spectra.f32");
        let (mut f, have) = crate::io::open_limited(&sp, &crate::io::DATASET_SPECTRA)?;
        let want = (samples.len() as u64) * (BANDS as u64) * 4;
        if have != want {
            return Err(ds_err(
                dir,
                format!(
                    "spectra.f32 has {have} bytes; {} rows × {BANDS} bands × 4 bytes = {want} (wrong spectrum size?)",
                    samples.len()
                ),
            ));
        }
        // Every image is there before the (large) spectra are read.
        for (n, smp) in samples.iter().enumerate() {
            if !smp.file.is_file() {
                return Err(ds_err(
                    dir,
                    format!(
                        "index.csv row {}: image {} is not a file",
                        n + 2,
                        smp.file.display()
                    ),
                ));
            }
        }
        // Read straight into the f32 buffer: the file is held once, never as bytes and floats.
        let mut spectra = vec![0f32; samples.len() * BANDS];
        std::io::Read::read_exact(&mut f, bytemuck::cast_slice_mut(&mut spectra))
            .map_err(|e| Error::io(&sp, e))?;
        for v in spectra.iter_mut() {
            *v = f32::from_bits(u32::from_le(v.to_bits()));
        }
        if let Some(i) = spectra.iter().position(|v| !v.is_finite()) {
            return Err(ds_err(
                dir,
                format!("spectra.f32: value {i} (row {}) is not finite", i / BANDS),
            ));
        }
        Ok(Dataset {
            dir: dir.to_path_buf(),
            samples,
            spectra,
        })
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are no rows (never true for an opened dataset).
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Row `i`'s target spectrum (1550 values).
    pub fn spectrum(&self, i: usize) -> &[f32] {
        &self.spectra[i * BANDS..(i + 1) * BANDS]
    }

    /// Indices of the rows whose split is one of `splits`.
    pub fn indices(&self, splits: &[&str]) -> Vec<usize> {
        (0..self.len())
            .filter(|&i| splits.contains(&self.samples[i].split.as_str()))
            .collect()
    }
}

/// Engine outputs over dataset rows, in the order asked for.
#[derive(Clone, Debug, Default)]
pub struct Predictions {
    /// Spectra, `n × 1550`.
    pub spectra: Vec<f32>,
    /// Terrain probabilities, `n × k`, when the weights have a terrain head.
    pub probs: Option<Vec<f32>>,
    /// Terrain classes (k).
    pub k: usize,
    /// Friction, when the weights have a friction head.
    pub friction: Option<Vec<f32>>,
    /// x_f texture statistics (the OOD score's input), `n × XF_STATS`.
    pub xf_stats: Vec<f32>,
}

impl Predictions {
    /// Row `j`'s predicted spectrum.
    pub fn spectrum(&self, j: usize) -> &[f32] {
        &self.spectra[j * BANDS..(j + 1) * BANDS]
    }
    /// Row `j`'s x_f texture statistics.
    pub fn xf_stats(&self, j: usize) -> &[f32] {
        use crate::model::config::XF_STATS;
        &self.xf_stats[j * XF_STATS..(j + 1) * XF_STATS]
    }
}

/// Runs the engine over rows `idx` in batches of `batch`; `progress` is told how many
/// patches each batch finished (a progress bar, say).
pub fn predict(
    engine: &mut Engine,
    ds: &Dataset,
    idx: &[usize],
    batch: usize,
    progress: Option<&dyn Fn(usize)>,
) -> Result<Predictions> {
    predict_rescaled(engine, ds, idx, batch, 1.0, progress)
}

/// [`predict`] on the patches seen at `scale`× magnification ([`rescale_crop`]; 1 = as stored).
pub fn predict_rescaled(
    engine: &mut Engine,
    ds: &Dataset,
    idx: &[usize],
    batch: usize,
    scale: f32,
    progress: Option<&dyn Fn(usize)>,
) -> Result<Predictions> {
    check_scale(scale)?;
    let mut p = Predictions::default();
    for chunk in idx.chunks(batch.max(1)) {
        let imgs = chunk
            .iter()
            .map(|&i| {
                let img = load_image(&ds.samples[i].file)?;
                Ok(if scale == 1.0 {
                    img
                } else {
                    rescale_crop(&img, scale)
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let out = engine.run_images(&imgs)?;
        for j in 0..out.len() {
            p.spectra.extend_from_slice(out.spectrum(j));
            p.xf_stats.extend_from_slice(out.xf_stats(j));
            if let Some(pr) = out.terrain_probs(j) {
                p.k = pr.len();
                p.probs.get_or_insert_with(Vec::new).extend_from_slice(pr);
            }
            if let Some(m) = out.friction(j) {
                p.friction.get_or_insert_with(Vec::new).push(m);
            }
        }
        if let Some(tick) = progress {
            tick(chunk.len());
        }
    }
    Ok(p)
}

/// Magnifications [`rescale_crop`] accepts: beyond these a crop is a handful of pixels or
/// mostly mirrored copies of the patch.
pub const SCALE_RANGE: (f32, f32) = (0.125, 8.0);

/// An error unless `scale` is finite and within [`SCALE_RANGE`].
pub fn check_scale(scale: f32) -> Result<()> {
    if !(scale.is_finite() && (SCALE_RANGE.0..=SCALE_RANGE.1).contains(&scale)) {
        return Err(Error::Input(format!(
            "rescale factor {scale} is outside {}..={}",
            SCALE_RANGE.0, SCALE_RANGE.1
        )));
    }
    Ok(())
}

/// Index `i` of a signal of length `n` mirrored past both ends (edge sample repeated).
fn mirror(i: i64, n: usize) -> usize {
    let n = n as i64;
    let i = i.rem_euclid(2 * n);
    (if i < n { i } else { 2 * n - 1 - i }) as usize
}

/// The patch as seen at `scale`× magnification, what a camera at another distance would
/// frame: the centred crop of side `floor(side / scale + 0.5)` of the patch, mirror-extended
/// past its edges when `scale` < 1. The engine then resizes it to the network input like any
/// patch. Same arithmetic as `python/train.py`'s `rescale_crop` (its training augmentation
/// takes such crops at random scales and offsets); `scale` is assumed checked by
/// [`check_scale`].
pub fn rescale_crop(img: &Rgb8, scale: f32) -> Rgb8 {
    let side = |s: usize| (((s as f64) / scale as f64 + 0.5).floor() as usize).max(1);
    let (cw, ch) = (side(img.width), side(img.height));
    let top = (img.height as i64 - ch as i64).div_euclid(2);
    let left = (img.width as i64 - cw as i64).div_euclid(2);
    let mut data = Vec::with_capacity(cw * ch * 3);
    for y in 0..ch {
        let sy = mirror(top + y as i64, img.height);
        let row = &img.data[sy * img.width * 3..(sy + 1) * img.width * 3];
        for x in 0..cw {
            let sx = mirror(left + x as i64, img.width);
            data.extend_from_slice(&row[sx * 3..sx * 3 + 3]);
        }
    }
    Rgb8 {
        width: cw,
        height: ch,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> Rgb8 {
        let data = (0..w * h)
            .flat_map(|i| [(i % w) as u8, (i / w) as u8, 7])
            .collect();
        Rgb8::new(w, h, data).unwrap()
    }

    #[test]
    fn mirror_repeats_the_edge_and_wraps() {
        let got: Vec<usize> = (-5..9).map(|i| mirror(i, 4)).collect();
        assert_eq!(got, vec![3, 3, 2, 1, 0, 0, 1, 2, 3, 3, 2, 1, 0, 0]);
    }

    #[test]
    fn rescale_two_takes_the_centre_half() {
        let c = rescale_crop(&ramp(64, 64), 2.0);
        assert_eq!((c.width, c.height), (32, 32));
        assert_eq!(&c.data[..3], &[16, 16, 7]); // pixel (16, 16) of the patch
        assert_eq!(&c.data[c.data.len() - 3..], &[47, 47, 7]);
    }

    #[test]
    fn rescale_half_mirrors_the_patch_around_itself() {
        let img = ramp(64, 64);
        let c = rescale_crop(&img, 0.5);
        assert_eq!((c.width, c.height), (128, 128));
        // the patch itself sits in the middle, unchanged
        for y in 0..64 {
            let a = &c.data[((y + 32) * 128 + 32) * 3..((y + 32) * 128 + 96) * 3];
            assert_eq!(a, &img.data[y * 64 * 3..(y + 1) * 64 * 3]);
        }
        // the first column mirrors column 31 of the patch (32 columns out, edge repeated)
        assert_eq!(&c.data[(32 * 128) * 3..(32 * 128) * 3 + 3], &[31, 0, 7]);
    }

    #[test]
    fn rescale_one_is_the_identity_and_bad_factors_are_refused() {
        let img = ramp(20, 13);
        assert_eq!(rescale_crop(&img, 1.0).data, img.data);
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY, 100.0] {
            assert!(check_scale(bad).is_err(), "{bad}");
        }
        assert!(check_scale(0.5).is_ok() && check_scale(2.0).is_ok());
    }
}
