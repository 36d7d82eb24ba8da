//! From image pixels to the ground grid the planner uses.
//!
//! Two projections: [`Projection::TopDown`] treats the image as a bird's-eye view (an
//! orthophoto or a downward camera) with a fixed ground size per pixel; [`Projection::Camera`]
//! is a calibrated camera ([`Camera`], any pose, plumb-bob distortion) over flat ground
//! (z = 0 in the robot frame). The grid is the planner's [`CostMap`] layout (OccupancyGrid:
//! row-major from the origin cell, +x along a row).
//!
//! [`GroundLookup`] holds, for every cell, the pixel that sees its centre; the cost map and
//! every layer are read through it, so they agree cell for cell.

use super::camera::Camera;
use crate::error::{Error, Result};
use crate::planner::costmap::{CostMap, UNKNOWN};

/// The ground rectangle a camera grid covers (robot frame, metres).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroundRect {
    /// Lowest x.
    pub x_min: f32,
    /// Highest x.
    pub x_max: f32,
    /// Lowest y.
    pub y_min: f32,
    /// Highest y.
    pub y_max: f32,
    /// Metres per cell.
    pub resolution: f32,
}

impl GroundRect {
    /// x ∈ [0, range], y ∈ [−half_width, half_width].
    pub fn ahead(range: f32, half_width: f32, resolution: f32) -> GroundRect {
        GroundRect {
            x_min: 0.0,
            x_max: range,
            y_min: -half_width,
            y_max: half_width,
            resolution,
        }
    }

    fn check(&self) -> Result<(usize, usize)> {
        let ok = [
            self.x_min,
            self.x_max,
            self.y_min,
            self.y_max,
            self.resolution,
        ]
        .iter()
        .all(|v| v.is_finite())
            && self.x_max > self.x_min
            && self.y_max > self.y_min
            && self.resolution > 0.0;
        if !ok {
            return Err(Error::Input(format!(
                "ground grid x [{}, {}] m, y [{}, {}] m at {} m a cell: bounds must be finite and ordered, resolution > 0",
                self.x_min, self.x_max, self.y_min, self.y_max, self.resolution
            )));
        }
        let w = ((self.x_max - self.x_min) / self.resolution).ceil() as usize;
        let h = ((self.y_max - self.y_min) / self.resolution).ceil() as usize;
        if w.saturating_mul(h) > 64_000_000 {
            return Err(Error::Input(format!(
                "ground grid of {w}×{h} cells is too large (at most 64 M cells)"
            )));
        }
        Ok((w.max(1), h.max(1)))
    }
}

/// How image pixels map onto the ground grid.
#[derive(Clone, Debug, PartialEq)]
pub enum Projection {
    /// The image is a top-down view, `resolution` metres per pixel; the grid has one cell
    /// per pixel and its origin at the image's bottom-left corner.
    TopDown {
        /// Metres per pixel.
        resolution: f32,
    },
    /// A calibrated camera over flat ground, onto the rectangle `grid`.
    Camera {
        /// The camera.
        camera: Box<Camera>,
        /// The ground rectangle and resolution.
        grid: GroundRect,
    },
}

/// The pixel seen by each cell of the ground grid.
#[derive(Clone, Debug)]
pub struct GroundLookup {
    /// The grid's geometry (its costs are meaningless; see [`GroundLookup::map`]).
    pub grid: CostMap,
    /// Per cell (row-major from the origin cell): `y * image_width + x` of the pixel that
    /// sees its centre, or `u32::MAX` for cells no pixel sees.
    pub pixel: Vec<u32>,
}

/// No pixel sees the cell.
pub const UNSEEN: u32 = u32::MAX;

impl GroundLookup {
    /// Builds the lookup for an `image_width × image_height` frame.
    pub fn new(projection: &Projection, image_width: usize, image_height: usize) -> Result<Self> {
        match projection {
            Projection::TopDown { resolution } => {
                let grid = CostMap::new(image_width, image_height, *resolution, [0.0, 0.0])?;
                let mut pixel = Vec::with_capacity(image_width * image_height);
                for iy in 0..image_height {
                    // map_server convention: the image's top row is the map's highest y
                    let v = image_height - 1 - iy;
                    pixel.extend((0..image_width).map(|u| (v * image_width + u) as u32));
                }
                Ok(GroundLookup { grid, pixel })
            }
            Projection::Camera { camera, grid: rect } => {
                let (w, h) = rect.check()?;
                let i = &camera.intrinsics;
                if (i.width, i.height) != (image_width, image_height) {
                    return Err(Error::Input(format!(
                        "the camera is calibrated for {}×{} images but the image is {image_width}×{image_height}",
                        i.width, i.height
                    )));
                }
                let grid =
                    CostMap::filled(w, h, rect.resolution, [rect.x_min, rect.y_min], UNKNOWN)?;
                let mut pixel = vec![UNSEEN; w * h];
                for iy in 0..h {
                    for ix in 0..w {
                        let (x, y) = grid.cell_center(ix, iy);
                        if let Some((u, v)) = camera.project([x as f64, y as f64, 0.0]) {
                            if let Some((u, v)) = camera.contains(u, v) {
                                pixel[iy * w + ix] = (v * image_width + u) as u32;
                            }
                        }
                    }
                }
                Ok(GroundLookup { grid, pixel })
            }
        }
    }

    /// The cost map whose cells take `cost_of_pixel(u, v)` of the pixel that sees them,
    /// [`UNKNOWN`] where none does.
    pub fn map(&self, image_width: usize, cost_of_pixel: impl Fn(usize, usize) -> u8) -> CostMap {
        let mut m = self.grid.clone();
        for (c, &p) in m.data_mut().iter_mut().zip(&self.pixel) {
            *c = if p == UNSEEN {
                UNKNOWN
            } else {
                let p = p as usize;
                cost_of_pixel(p % image_width, p / image_width)
            };
        }
        m
    }
}

/// Builds the ground grid: each cell takes `cost_of_pixel(u, v)` of the pixel that sees its
/// centre, [`UNKNOWN`] where no pixel does.
pub fn ground_grid(
    projection: &Projection,
    image_width: usize,
    image_height: usize,
    cost_of_pixel: impl Fn(usize, usize) -> u8,
) -> Result<CostMap> {
    Ok(GroundLookup::new(projection, image_width, image_height)?.map(image_width, cost_of_pixel))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::camera::Camera;

    fn cam() -> Box<Camera> {
        Box::new(
            Camera::pinhole(
                500.0,
                500.0,
                320.0,
                240.0,
                (640, 480),
                1.0,
                30f64.to_radians(),
            )
            .unwrap(),
        )
    }

    #[test]
    fn camera_grid_marks_unseen_cells_unknown() {
        // pixel cost = 10 in the left half of the image, 20 in the right half
        let p = Projection::Camera {
            camera: cam(),
            grid: GroundRect::ahead(6.0, 3.0, 0.1),
        };
        let m = ground_grid(&p, 640, 480, |u, _| if u < 320 { 10 } else { 20 }).unwrap();
        assert_eq!((m.width(), m.height()), (60, 60));
        assert_eq!(m.cost_at(0.05, 0.0), UNKNOWN); // under the camera: out of view
        assert_eq!(m.cost_at(2.0, 0.3), 10); // left of the robot
        assert_eq!(m.cost_at(2.0, -0.3), 20);
        assert_eq!(m.cost_at(2.0, 2.9), UNKNOWN); // beyond the field of view
        assert!(
            ground_grid(&p, 320, 240, |_, _| 0).is_err(),
            "calibrated size is checked"
        );
    }

    #[test]
    fn top_down_grid_flips_rows_like_map_server() {
        let p = Projection::TopDown { resolution: 0.5 };
        let m = ground_grid(&p, 3, 2, |u, v| (10 * v + u) as u8).unwrap();
        // top image row (v = 0) is the map's highest y
        assert_eq!(m.get(0, 1), 0);
        assert_eq!(m.get(2, 0), 12);
        assert!(ground_grid(&Projection::TopDown { resolution: 0.0 }, 3, 2, |_, _| 0).is_err());
    }
}
