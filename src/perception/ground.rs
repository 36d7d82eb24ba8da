//! From image pixels to the ground grid the planner uses (SPEC §3).
//!
//! Two projections: [`Projection::TopDown`] treats the image as a bird's-eye view (an
//! orthophoto or a downward camera) with a fixed ground size per pixel; [`Projection::Camera`]
//! is a pinhole camera above flat ground, looking forward and pitched down. The grid is the
//! planner's [`CostMap`] (OccupancyGrid layout: row-major from the origin cell, +x along a
//! row). In camera mode the robot frame has x forward, y left, the camera at (0, 0, height).

use crate::error::{Error, Result};
use crate::planner::costmap::{CostMap, UNKNOWN};

/// A pinhole camera above flat ground.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PinholeCamera {
    /// Focal length along image x (pixels).
    pub fx: f32,
    /// Focal length along image y (pixels).
    pub fy: f32,
    /// Principal point x (pixels).
    pub cx: f32,
    /// Principal point y (pixels).
    pub cy: f32,
    /// Height of the optical centre above the ground (m).
    pub height: f32,
    /// Downward pitch of the optical axis from horizontal (rad).
    pub pitch: f32,
}

impl PinholeCamera {
    /// Checks the values are usable.
    pub fn validate(&self) -> Result<()> {
        let ok = [self.fx, self.fy, self.cx, self.cy, self.height, self.pitch]
            .iter()
            .all(|v| v.is_finite())
            && self.fx > 0.0
            && self.fy > 0.0
            && self.height > 0.0
            && self.pitch.abs() < std::f32::consts::FRAC_PI_2;
        if ok {
            Ok(())
        } else {
            Err(Error::Input(format!(
                "camera: focal lengths and height must be finite and > 0 and |pitch| < 90° \
                 (got fx {}, fy {}, cx {}, cy {}, height {} m, pitch {}°)",
                self.fx,
                self.fy,
                self.cx,
                self.cy,
                self.height,
                self.pitch.to_degrees()
            )))
        }
    }

    /// The pixel (u, v) that sees ground point (x forward, y left), or `None` behind the
    /// camera.
    pub fn project(&self, x: f32, y: f32) -> Option<(f32, f32)> {
        let (s, c) = self.pitch.sin_cos();
        let d = [x, y, -self.height];
        // optical axis, image-right and image-down directions in the robot frame
        let zc = d[0] * c - d[2] * s;
        let xc = -d[1];
        let yc = -d[0] * s - d[2] * c;
        (zc > 1e-6).then(|| (self.fx * xc / zc + self.cx, self.fy * yc / zc + self.cy))
    }
}

/// How image pixels map onto the ground grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// The image is a top-down view, `resolution` metres per pixel; the grid has one cell
    /// per pixel and its origin at the image's bottom-left corner.
    TopDown {
        /// Metres per pixel.
        resolution: f32,
    },
    /// A pinhole camera over flat ground; the grid covers x ∈ [0, `range`], y ∈
    /// [−`half_width`, `half_width`] at `resolution` metres per cell.
    Camera {
        /// The camera.
        camera: PinholeCamera,
        /// Forward extent of the grid (m).
        range: f32,
        /// Half the lateral extent (m).
        half_width: f32,
        /// Metres per cell.
        resolution: f32,
    },
}

/// Builds the ground grid: each cell takes `cost_of_pixel(u, v)` of the pixel that sees its
/// centre, [`UNKNOWN`] where no pixel does.
pub fn ground_grid(
    projection: &Projection,
    image_width: usize,
    image_height: usize,
    cost_of_pixel: impl Fn(usize, usize) -> u8,
) -> Result<CostMap> {
    match *projection {
        Projection::TopDown { resolution } => {
            let mut m = CostMap::new(image_width, image_height, resolution, [0.0, 0.0])?;
            for iy in 0..image_height {
                for ix in 0..image_width {
                    // map_server convention: the image's top row is the map's highest y
                    m.set(ix, iy, cost_of_pixel(ix, image_height - 1 - iy));
                }
            }
            Ok(m)
        }
        Projection::Camera {
            camera,
            range,
            half_width,
            resolution,
        } => {
            camera.validate()?;
            let ok = [range, half_width, resolution]
                .iter()
                .all(|v| v.is_finite() && *v > 0.0);
            if !ok {
                return Err(Error::Input(format!(
                    "ground grid range {range} m, half width {half_width} m, resolution {resolution} m must be finite and > 0"
                )));
            }
            let w = (range / resolution).ceil() as usize;
            let h = (2.0 * half_width / resolution).ceil() as usize;
            let mut m = CostMap::filled(w, h, resolution, [0.0, -half_width], UNKNOWN)?;
            for iy in 0..h {
                for ix in 0..w {
                    let (x, y) = m.cell_center(ix, iy);
                    if let Some((u, v)) = camera.project(x, y) {
                        if u >= 0.0 && v >= 0.0 {
                            let (u, v) = (u as usize, v as usize);
                            if u < image_width && v < image_height {
                                m.set(ix, iy, cost_of_pixel(u, v));
                            }
                        }
                    }
                }
            }
            Ok(m)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> PinholeCamera {
        PinholeCamera {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
            height: 1.0,
            pitch: 30f32.to_radians(),
        }
    }

    #[test]
    fn the_optical_axis_hits_the_ground_at_the_principal_point() {
        let c = cam();
        // axis at 30° down from 1 m: ground at x = 1/tan 30°
        let x = 1.0 / c.pitch.tan();
        let (u, v) = c.project(x, 0.0).unwrap();
        assert!(
            (u - 320.0).abs() < 1e-3 && (v - 240.0).abs() < 1e-3,
            "{u} {v}"
        );
        // left of the robot is left in the image; farther is higher in the image
        assert!(c.project(x, 0.5).unwrap().0 < 320.0);
        assert!(c.project(2.0 * x, 0.0).unwrap().1 < 240.0);
        assert!(c.project(-1.0, 0.0).is_none());
    }

    #[test]
    fn camera_grid_marks_unseen_cells_unknown() {
        // pixel cost = 10 in the left half of the image, 20 in the right half
        let p = Projection::Camera {
            camera: cam(),
            range: 6.0,
            half_width: 3.0,
            resolution: 0.1,
        };
        let m = ground_grid(&p, 640, 480, |u, _| if u < 320 { 10 } else { 20 }).unwrap();
        assert_eq!((m.width(), m.height()), (60, 60));
        assert_eq!(m.cost_at(0.05, 0.0), UNKNOWN); // under the camera: out of view
        assert_eq!(m.cost_at(2.0, 0.3), 10); // left of the robot
        assert_eq!(m.cost_at(2.0, -0.3), 20);
        assert_eq!(m.cost_at(2.0, 2.9), UNKNOWN); // beyond the field of view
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
