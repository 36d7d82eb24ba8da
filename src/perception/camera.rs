//! A calibrated camera and where it sits on the robot: ROS `camera_info` intrinsics (with
//! plumb-bob distortion) and a pose in the robot/ground frame.
//!
//! Frames (ROS REP 103): the robot frame has x forward, y left, z up, the ground at z = 0.
//! The pose is that of the camera's *body* frame (ROS `camera_link`: x along the optical
//! axis, y left, z up) in the robot frame: a translation and either roll/pitch/yaw
//! (R = Rz(yaw)·Ry(pitch)·Rx(roll); positive pitch looks down) or a quaternion. The optical
//! frame (z forward, x right, y down) is the fixed rotation from it that ROS uses.
//!
//! The camera file is a ROS `camera_info` YAML as `camera_calibration` writes it, with a
//! `pose:` block beside the calibration keys:
//!
//! ```yaml
//! image_width: 1280
//! image_height: 720
//! camera_matrix: {rows: 3, cols: 3, data: [900, 0, 640, 0, 900, 360, 0, 0, 1]}
//! distortion_model: plumb_bob
//! distortion_coefficients: {rows: 1, cols: 5, data: [-0.1, 0.01, 0, 0, 0]}
//! pose:
//!   translation: [0.0, 0.0, 1.2]   # metres, robot frame
//!   rpy_deg: [0, 25, 0]            # or rpy: [radians], or quaternion: [x, y, z, w]
//! ```
//!
//! `rectification_matrix` and `projection_matrix` are read by ROS for rectified images; the
//! frames here are the raw ones, so they are ignored.

use crate::error::{Error, Result};
use serde_norway::Value;
use std::path::Path;

/// Pinhole intrinsics.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Intrinsics {
    /// Focal length along image x (pixels).
    pub fx: f64,
    /// Focal length along image y (pixels).
    pub fy: f64,
    /// Principal point x (pixels).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
}

/// Plumb-bob (Brown–Conrady) distortion, as ROS `camera_info` and OpenCV order it.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize)]
pub struct PlumbBob {
    /// Radial r².
    pub k1: f64,
    /// Radial r⁴.
    pub k2: f64,
    /// Tangential.
    pub p1: f64,
    /// Tangential.
    pub p2: f64,
    /// Radial r⁶.
    pub k3: f64,
}

impl PlumbBob {
    /// Distorts normalised image coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Inverts [`PlumbBob::distort`] by fixed-point iteration (as OpenCV's undistortPoints).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            x = (xd - dx) / radial;
            y = (yd - dy) / radial;
        }
        (x, y)
    }
}

/// A camera: intrinsics, optional distortion, and its pose on the robot.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Camera {
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Plumb-bob distortion (`None`: an ideal pinhole).
    pub distortion: Option<PlumbBob>,
    /// Optical centre in the robot frame (m).
    pub translation: [f64; 3],
    /// Rotation of the camera body frame in the robot frame (row-major; columns are the
    /// body axes in robot coordinates).
    pub rotation: [[f64; 3]; 3],
    /// Largest r² (normalised, undistorted) the distortion model is trusted to: a little
    /// beyond the image corners, and below any fold of the radial polynomial.
    #[serde(skip)]
    r2_max: f64,
}

/// R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn rotation_rpy(roll: f64, pitch: f64, yaw: f64) -> [[f64; 3]; 3] {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// Rotation of a unit quaternion (x, y, z, w); `None` if it is not normalisable.
pub fn rotation_quaternion(q: [f64; 4]) -> Option<[[f64; 3]; 3]> {
    let n = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
    if !(n.is_finite() && n > 1e-9) {
        return None;
    }
    let [x, y, z, w] = q.map(|v| v / n);
    Some([
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ])
}

/// Intrinsics a live source gives with each frame (ROS `camera_info`: fx, fy, cx, cy and the
/// image size, which some drivers leave 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameIntrinsics {
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Image width (0: unset).
    pub width: u32,
    /// Image height (0: unset).
    pub height: u32,
}

impl Camera {
    /// This camera with its intrinsics replaced by `k`'s fx, fy, cx, cy and image size (a
    /// size of 0, which some drivers leave unset, keeps `frame_size`); the pose and
    /// distortion stay (`camera_info` has no extrinsics, and rsnet reads only its `k`).
    pub fn with_intrinsics(
        &self,
        k: &FrameIntrinsics,
        frame_size: (usize, usize),
    ) -> Result<Camera> {
        let (width, height) = if k.width == 0 || k.height == 0 {
            frame_size
        } else {
            (k.width as usize, k.height as usize)
        };
        // Through `Camera::new`: it checks the values and recomputes what depends on them.
        Camera::new(
            Intrinsics {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
                width,
                height,
            },
            self.distortion,
            self.translation,
            self.rotation,
        )
    }

    /// A camera from its parts; checks every value is finite and usable.
    pub fn new(
        intrinsics: Intrinsics,
        distortion: Option<PlumbBob>,
        translation: [f64; 3],
        rotation: [[f64; 3]; 3],
    ) -> Result<Camera> {
        let i = &intrinsics;
        let bad = |m: String| Err(Error::Input(format!("camera: {m}")));
        if !(i.fx.is_finite() && i.fy.is_finite() && i.fx > 0.0 && i.fy > 0.0) {
            return bad(format!(
                "focal lengths must be finite and > 0 (fx {}, fy {})",
                i.fx, i.fy
            ));
        }
        if !(i.cx.is_finite() && i.cy.is_finite()) {
            return bad(format!(
                "principal point must be finite ({}, {})",
                i.cx, i.cy
            ));
        }
        if i.width == 0 || i.height == 0 {
            return bad(format!("image size {}×{} must be ≥ 1", i.width, i.height));
        }
        if !translation.iter().all(|v| v.is_finite()) {
            return bad(format!("translation must be finite ({translation:?})"));
        }
        if !rotation.iter().flatten().all(|v| v.is_finite()) {
            return bad("rotation must be finite".into());
        }
        if let Some(d) = &distortion {
            if ![d.k1, d.k2, d.p1, d.p2, d.k3].iter().all(|v| v.is_finite()) {
                return bad(format!("distortion coefficients must be finite ({d:?})"));
            }
        }
        let mut cam = Camera {
            intrinsics,
            distortion,
            translation,
            rotation,
            r2_max: f64::INFINITY,
        };
        cam.r2_max = cam.trusted_r2();
        Ok(cam)
    }

    /// The forward-looking pinhole of `rsnet map --camera fx,fy,cx,cy,h,pitch_deg`: height
    /// `h` above the ground, pitched down by `pitch`, no distortion.
    pub fn pinhole(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        size: (usize, usize),
        height: f64,
        pitch: f64,
    ) -> Result<Camera> {
        if !(height.is_finite()
            && height > 0.0
            && pitch.is_finite()
            && pitch.abs() < std::f64::consts::FRAC_PI_2)
        {
            return Err(Error::Input(format!(
                "camera: height must be finite and > 0 and |pitch| < 90° (got {height} m, {}°)",
                pitch.to_degrees()
            )));
        }
        Camera::new(
            Intrinsics {
                fx,
                fy,
                cx,
                cy,
                width: size.0,
                height: size.1,
            },
            None,
            [0.0, 0.0, height],
            rotation_rpy(0.0, pitch, 0.0),
        )
    }

    /// r² up to which the distortion polynomial is trusted: 1.2 × the largest r² of the
    /// undistorted image corners, cut at the first radius where r·radial(r) stops growing.
    fn trusted_r2(&self) -> f64 {
        let Some(d) = self.distortion else {
            return f64::INFINITY;
        };
        let i = &self.intrinsics;
        let mut r2: f64 = 0.0;
        for (u, v) in [
            (0.0, 0.0),
            (i.width as f64, 0.0),
            (0.0, i.height as f64),
            (i.width as f64, i.height as f64),
        ] {
            let (x, y) = d.undistort((u - i.cx) / i.fx, (v - i.cy) / i.fy);
            r2 = r2.max(x * x + y * y);
        }
        let r_max = (1.2 * r2).sqrt().max(1e-6);
        let radial = |r: f64| r * (1.0 + r * r * (d.k1 + r * r * (d.k2 + r * r * d.k3)));
        let steps = 2000;
        let mut prev = 0.0;
        for s in 1..=steps {
            let r = r_max * s as f64 / steps as f64;
            let v = radial(r);
            if v <= prev {
                let r = r_max * (s - 1) as f64 / steps as f64;
                return r * r;
            }
            prev = v;
        }
        r_max * r_max
    }

    /// Depth of a robot-frame point along the optical axis (m; ≤ 0: behind the camera).
    pub fn depth(&self, p: [f64; 3]) -> f64 {
        let r = &self.rotation;
        let d = [
            p[0] - self.translation[0],
            p[1] - self.translation[1],
            p[2] - self.translation[2],
        ];
        r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2]
    }

    /// The pixel (u, v) where a robot-frame point appears, or `None` when it is behind the
    /// camera or outside the range the distortion model holds for. The pixel may still be
    /// outside the image ([`Camera::contains`]).
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        let d = [
            p[0] - self.translation[0],
            p[1] - self.translation[1],
            p[2] - self.translation[2],
        ];
        let r = &self.rotation;
        // body = Rᵀ·d
        let b = [
            r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
            r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
            r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
        ];
        // optical frame: z forward (body x), x right (−body y), y down (−body z)
        let (xo, yo, zo) = (-b[1], -b[2], b[0]);
        if zo <= 1e-9 {
            return None;
        }
        let (xn, yn) = (xo / zo, yo / zo);
        let (xd, yd) = match &self.distortion {
            Some(dist) => {
                if xn * xn + yn * yn > self.r2_max {
                    return None;
                }
                dist.distort(xn, yn)
            }
            None => (xn, yn),
        };
        let i = &self.intrinsics;
        Some((i.fx * xd + i.cx, i.fy * yd + i.cy))
    }

    /// The image pixel containing (u, v), if it is inside the image.
    pub fn contains(&self, u: f64, v: f64) -> Option<(usize, usize)> {
        let i = &self.intrinsics;
        (u >= 0.0 && v >= 0.0 && u < i.width as f64 && v < i.height as f64)
            .then_some((u as usize, v as usize))
    }

    /// Reads a camera YAML (see the module docs). Every problem names the file and field.
    pub fn load(path: &Path) -> Result<Camera> {
        // Bounded like every other file the engine reads: a camera file is a few dozen lines.
        let text = crate::io::read_text_limited(path, &crate::io::CAMERA_YAML)?;
        let err = |field: &str, m: String| {
            Error::Input(format!("camera file {}: {field}: {m}", path.display()))
        };
        let depth = crate::planner::costmap::yaml_depth(&text);
        let max = crate::planner::costmap::MAX_YAML_DEPTH;
        if depth > max {
            return Err(err(
                "YAML",
                format!("nests {depth} levels deep, more than the {max} a camera file may"),
            ));
        }
        let doc: Value = serde_norway::from_str(&text).map_err(|e| err("YAML", e.to_string()))?;
        if !doc.is_mapping() {
            return Err(err("YAML", "expected a mapping of camera_info keys".into()));
        }
        let num = |v: &Value, field: &str| -> Result<f64> {
            let x = v
                .as_f64()
                .ok_or_else(|| err(field, format!("expected a number, got {}", show(v))))?;
            if x.is_finite() {
                Ok(x)
            } else {
                Err(err(field, format!("must be finite (got {x})")))
            }
        };
        let get = |v: &Value, key: &str, field: &str| -> Result<Value> {
            v.get(key)
                .cloned()
                .ok_or_else(|| err(field, "missing".into()))
        };
        let list = |v: &Value, field: &str, n: &[usize]| -> Result<Vec<f64>> {
            let seq = v.as_sequence().ok_or_else(|| {
                err(
                    field,
                    format!("expected a list of numbers, got {}", show(v)),
                )
            })?;
            if !n.contains(&seq.len()) {
                return Err(err(
                    field,
                    format!("expected {n:?} numbers, got {}", seq.len()),
                ));
            }
            seq.iter()
                .enumerate()
                .map(|(i, x)| num(x, &format!("{field}[{i}]")))
                .collect()
        };
        let size = |key: &str| -> Result<usize> {
            let v = get(&doc, key, key)?;
            let x = num(&v, key)?;
            if x >= 1.0 && x.fract() == 0.0 && x <= crate::preprocess::MAX_SIDE as f64 {
                Ok(x as usize)
            } else {
                Err(err(
                    key,
                    format!("must be a whole number of pixels ≥ 1 (got {x})"),
                ))
            }
        };
        let (width, height) = (size("image_width")?, size("image_height")?);
        let k = list(
            &get(
                &get(&doc, "camera_matrix", "camera_matrix")?,
                "data",
                "camera_matrix.data",
            )?,
            "camera_matrix.data",
            &[9],
        )?;
        let intrinsics = Intrinsics {
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            width,
            height,
        };
        let model = doc
            .get("distortion_model")
            .and_then(Value::as_str)
            .unwrap_or("");
        let coeffs = match doc.get("distortion_coefficients") {
            Some(d) => Some(list(
                &get(d, "data", "distortion_coefficients.data")?,
                "distortion_coefficients.data",
                &[0, 4, 5],
            )?),
            None => None,
        };
        let distortion = match (model, coeffs) {
            (_, None) => None,
            (_, Some(c)) if c.iter().all(|v| *v == 0.0) => None,
            ("plumb_bob" | "", Some(c)) => Some(PlumbBob {
                k1: c[0],
                k2: c[1],
                p1: c[2],
                p2: c[3],
                k3: c.get(4).copied().unwrap_or(0.0),
            }),
            (m, Some(_)) => {
                return Err(err(
                    "distortion_model",
                    format!("\"{m}\" is not supported (plumb_bob is; or rectify the images and give zero coefficients)"),
                ))
            }
        };
        let pose = get(&doc, "pose", "pose")?;
        let t = list(
            &get(&pose, "translation", "pose.translation")?,
            "pose.translation",
            &[3],
        )?;
        let rotation = if let Some(q) = pose.get("quaternion") {
            let q = list(q, "pose.quaternion", &[4])?;
            rotation_quaternion([q[0], q[1], q[2], q[3]])
                .ok_or_else(|| err("pose.quaternion", "has zero length".into()))?
        } else if let Some(r) = pose.get("rpy_deg") {
            let r = list(r, "pose.rpy_deg", &[3])?;
            rotation_rpy(r[0].to_radians(), r[1].to_radians(), r[2].to_radians())
        } else if let Some(r) = pose.get("rpy") {
            let r = list(r, "pose.rpy", &[3])?;
            rotation_rpy(r[0], r[1], r[2])
        } else {
            return Err(err(
                "pose",
                "needs one of quaternion: [x, y, z, w], rpy_deg: [r, p, y] or rpy: [r, p, y]"
                    .into(),
            ));
        };
        Camera::new(intrinsics, distortion, [t[0], t[1], t[2]], rotation)
            .map_err(|e| err("values", e.to_string()))
    }
}

fn show(v: &Value) -> String {
    serde_norway::to_string(v)
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "?".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(distortion: Option<PlumbBob>) -> Camera {
        Camera::new(
            Intrinsics {
                fx: 500.0,
                fy: 500.0,
                cx: 320.0,
                cy: 240.0,
                width: 640,
                height: 480,
            },
            distortion,
            [0.0, 0.0, 1.0],
            rotation_rpy(0.0, 30f64.to_radians(), 0.0),
        )
        .unwrap()
    }

    #[test]
    fn the_optical_axis_hits_the_ground_at_the_principal_point() {
        let c = cam(None);
        let x = 1.0 / 30f64.to_radians().tan();
        let (u, v) = c.project([x, 0.0, 0.0]).unwrap();
        assert!(
            (u - 320.0).abs() < 1e-9 && (v - 240.0).abs() < 1e-9,
            "{u} {v}"
        );
        // left of the robot is left in the image; farther is higher in the image
        assert!(c.project([x, 0.5, 0.0]).unwrap().0 < 320.0);
        assert!(c.project([2.0 * x, 0.0, 0.0]).unwrap().1 < 240.0);
        assert!(c.project([-1.0, 0.0, 0.0]).is_none());
    }

    #[test]
    fn yaw_turns_the_view_and_quaternions_agree_with_rpy() {
        // camera yawed 90° left: a point on the robot's left (+y) is straight ahead
        let mut c = cam(None);
        c.rotation = rotation_rpy(0.0, 30f64.to_radians(), 90f64.to_radians());
        let d = 1.0 / 30f64.to_radians().tan();
        let (u, v) = c.project([0.0, d, 0.0]).unwrap();
        assert!((u - 320.0).abs() < 1e-9 && (v - 240.0).abs() < 1e-9);
        // q for yaw 90° then pitch 30° = q_z(90°)·q_y(30°)
        let (hz, hy) = (45f64.to_radians(), 15f64.to_radians());
        let q = [
            -hz.sin() * hy.sin(),
            hz.cos() * hy.sin(),
            hz.sin() * hy.cos(),
            hz.cos() * hy.cos(),
        ];
        let r = rotation_quaternion(q).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                assert!((r[i][j] - c.rotation[i][j]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn plumb_bob_round_trips_and_bends_outwards_for_negative_k1() {
        let d = PlumbBob {
            k1: -0.2,
            k2: 0.05,
            p1: 0.001,
            p2: -0.002,
            k3: 0.0,
        };
        let (x, y) = (0.31, -0.22);
        let (xd, yd) = d.distort(x, y);
        let (xu, yu) = d.undistort(xd, yd);
        assert!((xu - x).abs() < 1e-10 && (yu - y).abs() < 1e-10);
        // barrel: the distorted point is nearer the centre
        assert!(xd * xd + yd * yd < x * x + y * y);
        let c = cam(Some(d));
        let p = [4.0, 1.0, 0.0];
        let (u0, v0) = cam(None).project(p).unwrap();
        let (u1, v1) = c.project(p).unwrap();
        assert!((u1 - 320.0).abs() < (u0 - 320.0).abs());
        assert!((v1 - v0).abs() > 0.1);
    }
}
