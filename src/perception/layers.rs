//! The multi-layer ground grid (grid_map style: named layers over one geometry) and its
//! files: one `.npy` per layer (numpy reads them with `np.load`) and a YAML header.
//!
//! Every layer is a `height × width` array on the cost map's cells, row-major from the origin
//! cell (`array[iy, ix]`, +x along a row: the OccupancyGrid order, *not* flipped like the
//! cost map's PNG). Layers: `label` (class index as float32, NaN = none), `friction` (μ,
//! float32, NaN = none), `ood` (OOD score, float32, NaN = none), `cost` (uint8, costmap_2d
//! scale, 255 unknown) and `points` (uint32, cloud points that fell in the cell).

use crate::error::Result;
use crate::planner::costmap::CostMap;
use std::path::Path;

/// The layers of one ground grid.
#[derive(Clone, Debug)]
pub struct GroundLayers {
    /// The cost layer, and the geometry every layer shares.
    pub cost: CostMap,
    /// Class index per cell (NaN: none).
    pub label: Vec<f32>,
    /// μ per cell (NaN: none).
    pub friction: Vec<f32>,
    /// The conservative bound μ_lo per cell (NaN: none, or weights without the bound).
    pub friction_lo: Vec<f32>,
    /// OOD score per cell (NaN: none).
    pub ood: Vec<f32>,
    /// Cloud points per cell.
    pub points: Vec<u32>,
}

/// A numpy `.npy` (format 1.0) of a C-order 2-D array.
fn npy(descr: &str, shape: (usize, usize), data: &[u8]) -> Vec<u8> {
    let mut dict = format!(
        "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({}, {}), }}",
        shape.0, shape.1
    );
    // magic (6) + version (2) + header length (2) + dict + '\n', padded to a multiple of 64
    let total = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat(total.next_multiple_of(64) - total));
    dict.push('\n');
    let mut out = Vec::with_capacity(10 + dict.len() + data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend_from_slice(data);
    out
}

impl GroundLayers {
    /// Writes `layers.yaml` and `layer_<name>.npy` into `dir`, atomically each.
    pub fn save(&self, dir: &Path, labels: &[String]) -> Result<()> {
        let (w, h) = (self.cost.width(), self.cost.height());
        let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let files: [(&str, &str, Vec<u8>, &str, &str); 6] = [
            (
                "label",
                "<f4",
                f32s(&self.label),
                ".nan",
                "class index into labels",
            ),
            (
                "friction",
                "<f4",
                f32s(&self.friction),
                ".nan",
                "friction coefficient mu",
            ),
            (
                "friction_lo",
                "<f4",
                f32s(&self.friction_lo),
                ".nan",
                "conservative friction bound mu_lo (true mu >= mu_lo on ~90 % of validation patches)",
            ),
            (
                "ood",
                "<f4",
                f32s(&self.ood),
                ".nan",
                "OOD score (relative Mahalanobis; > ood_threshold is an outlier)",
            ),
            (
                "cost",
                "|u1",
                self.cost.data().to_vec(),
                "255",
                "costmap_2d cost: 0 free .. 252, 253 inscribed, 254 lethal, 255 unknown",
            ),
            (
                "points",
                "<u4",
                self.points.iter().flat_map(|x| x.to_le_bytes()).collect(),
                "0",
                "point-cloud points in the cell",
            ),
        ];
        let mut yaml = String::from(
            "# rsnet ground layers: each layer_<name>.npy is a height x width array, row-major\n\
             # from the origin cell (array[iy, ix], +x along a row; not flipped like costmap.png)\n\
             format: rsnet-layers-1\nframe: robot  # x forward, y left, metres\n",
        );
        let [ox, oy] = self.cost.origin();
        yaml.push_str(&format!(
            "resolution: {}\norigin: [{}, {}]  # lower-left corner of cell (0, 0)\nwidth: {w}\nheight: {h}\n",
            self.cost.resolution(),
            ox,
            oy
        ));
        yaml.push_str(&format!(
            "labels: [{}]\nlayers:\n",
            labels
                .iter()
                .map(|l| format!("{l:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        for (name, descr, data, none, what) in files {
            let file = format!("layer_{name}.npy");
            crate::io::write_atomic(&dir.join(&file), &npy(descr, (h, w), &data))?;
            let dtype = match descr {
                "<f4" => "float32",
                "|u1" => "uint8",
                _ => "uint32",
            };
            yaml.push_str(&format!(
                "  {name}: {{file: {file}, dtype: {dtype}, none: {none}, meaning: \"{what}\"}}\n"
            ));
        }
        crate::io::write_atomic(&dir.join("layers.yaml"), yaml.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_says_the_shape() {
        let b = npy("<f4", (2, 3), &[0u8; 24]);
        let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hl) % 64, 0);
        let head = std::str::from_utf8(&b[10..10 + hl]).unwrap();
        assert!(
            head.contains("'shape': (2, 3)") && head.ends_with('\n'),
            "{head}"
        );
        assert_eq!(b.len(), 10 + hl + 24);
    }
}
