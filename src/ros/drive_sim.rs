//! A synthetic drive: a camera on a robot moving over a flat textured ground whose class
//! regions are known, its frames rendered by ray casting from the known poses, and written
//! as a ROS 2 bag (images, `/odom`, `/tf`, `/tf_static`). What `tests/terrain_map.rs` checks
//! the fused map against, and what `docs/terrain_map.md` maps.
//!
//! The ground: the Voronoi cells of seeds on a jittered lattice (borders bent by a smooth
//! wobble), each cell one class, filled with that class's texture tile repeated at
//! `texel_m` metres a texel. Rendering: per pixel, 2 × 2 rays through the pinhole (no
//! distortion) to the plane z = 0 of the odometry frame, each taking the nearest texel;
//! rays that miss the ground are sky grey.

use super::cdr::CdrWriter;
use super::image_msg::{Header, Stamp};
use crate::error::{Error, Result};
use crate::perception::camera::Camera;
use crate::perception::terrain_map::Pose2;
use crate::preprocess::Rgb8;
use std::path::Path;

/// The textured ground.
#[derive(Clone, Debug)]
pub struct GroundScene {
    /// One texture per class.
    pub tiles: Vec<Rgb8>,
    /// Metres a texel.
    pub texel_m: f64,
    /// Region seeds: position (m) and class.
    pub seeds: Vec<([f64; 2], usize)>,
}

/// SplitMix64 in [0, 1): the same scene on every machine.
fn unit(seed: u64, i: u64) -> f64 {
    let mut z = seed
        .wrapping_add(i.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

/// The synthetic drive's camera: 640×480, f = 500 px, 1 m up, pitched 50° down.
pub fn drive_camera() -> Result<Camera> {
    Camera::pinhole(
        500.0,
        500.0,
        320.0,
        240.0,
        (640, 480),
        1.0,
        50f64.to_radians(),
    )
}

impl GroundScene {
    /// The synthetic drive's ground (the tests', the examples' and the docs' figures): the
    /// first patch of each of `labels` in the test subset at `subset` (its `index.csv`
    /// order), 3 mm texels, ±8 m, a seed every 2 m, seed 7.
    pub fn of_subset(subset: &Path, labels: &[String]) -> Result<Self> {
        let index = std::fs::read_to_string(subset.join("index.csv"))
            .map_err(|e| Error::io(subset.join("index.csv"), e))?;
        let mut tiles = Vec::with_capacity(labels.len());
        for c in labels {
            let file = index
                .lines()
                .skip(1)
                .find(|l| l.split(',').nth(1) == Some(c.as_str()))
                .and_then(|l| l.split(',').next())
                .ok_or_else(|| Error::Other(format!("no {c} patch in {}", subset.display())))?;
            tiles.push(crate::preprocess::load_image(&subset.join(file))?);
        }
        GroundScene::new(tiles, 0.003, 8.0, 2.0, 7)
    }

    /// Seeds every `spacing` m over `[-half, half]²`, jittered by up to ±30 % of the spacing,
    /// classes laid diagonally so that lattice neighbours differ (with ≥ 3 tiles).
    pub fn new(tiles: Vec<Rgb8>, texel_m: f64, half: f64, spacing: f64, seed: u64) -> Result<Self> {
        if tiles.len() < 3 || !(texel_m > 0.0 && half > 0.0 && spacing > 0.0) {
            return Err(Error::Input(
                "ground scene: at least three tiles, positive texel size, extent and spacing"
                    .into(),
            ));
        }
        let n = (2.0 * half / spacing).ceil() as i64 + 1;
        let k = tiles.len();
        let mut seeds = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let id = (j * n + i) as u64;
                let x = -half + i as f64 * spacing + 0.6 * spacing * (unit(seed, 2 * id) - 0.5);
                let y = -half + j as f64 * spacing + 0.6 * spacing * (unit(seed, 2 * id + 1) - 0.5);
                // horizontal neighbours differ by 1, vertical ones by 2 (mod the classes)
                let class = ((i + 2 * j) as usize) % k;
                seeds.push(([x, y], class));
            }
        }
        Ok(GroundScene {
            tiles,
            texel_m,
            seeds,
        })
    }

    /// The class of the ground at odometry point (x, y).
    pub fn class_at(&self, x: f64, y: f64) -> usize {
        let px = x + 0.25 * (y / 0.7).sin() * (x / 1.1).cos();
        let py = y + 0.25 * (x / 0.9).sin() * (y / 1.3).cos();
        let mut best = (f64::INFINITY, 0);
        for &([sx, sy], c) in &self.seeds {
            let d = (px - sx).powi(2) + (py - sy).powi(2);
            if d < best.0 {
                best = (d, c);
            }
        }
        best.1
    }

    fn texel(&self, x: f64, y: f64) -> [u8; 3] {
        let t = &self.tiles[self.class_at(x, y)];
        let u = ((x / self.texel_m).floor() as i64).rem_euclid(t.width as i64) as usize;
        // image rows run down: +y of the ground is up the tile
        let v = ((-y / self.texel_m).floor() as i64).rem_euclid(t.height as i64) as usize;
        let i = (v * t.width + u) * 3;
        [t.data[i], t.data[i + 1], t.data[i + 2]]
    }

    /// The frame `camera` (its pose on the robot) sees with the robot at `pose`.
    pub fn render(&self, camera: &Camera, pose: Pose2) -> Result<Rgb8> {
        let i = camera.intrinsics;
        let (w, h) = (i.width, i.height);
        let (s, c) = pose.yaw.sin_cos();
        let r = camera.rotation;
        let t = camera.translation;
        let origin = [
            pose.x + c * t[0] - s * t[1],
            pose.y + s * t[0] + c * t[1],
            t[2],
        ];
        let mut data = Vec::with_capacity(w * h * 3);
        for v in 0..h {
            for u in 0..w {
                let mut acc = [0u32; 3];
                for (du, dv) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                    let xn = (u as f64 + du - i.cx) / i.fx;
                    let yn = (v as f64 + dv - i.cy) / i.fy;
                    // optical (xn, yn, 1) → body (1, −xn, −yn) → robot (R · body) → odom
                    let b = [1.0, -xn, -yn];
                    let d: [f64; 3] =
                        std::array::from_fn(|k| r[k][0] * b[0] + r[k][1] * b[1] + r[k][2] * b[2]);
                    let d = [c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]];
                    let px = if d[2] < -1e-6 {
                        let l = -origin[2] / d[2];
                        self.texel(origin[0] + l * d[0], origin[1] + l * d[1])
                    } else {
                        [150, 160, 175]
                    };
                    for k in 0..3 {
                        acc[k] += px[k] as u32;
                    }
                }
                data.extend(acc.map(|a| ((a + 2) / 4) as u8));
            }
        }
        Rgb8::new(w, h, data)
    }
}

/// The drive of the tests and docs: once round a circle of `radius` m centred on the
/// origin, counter-clockwise, starting at (radius, 0) facing +y, in `period` s.
pub fn circle(radius: f64, period: f64, t: f64) -> Pose2 {
    let a = 2.0 * std::f64::consts::PI * t / period;
    Pose2 {
        x: radius * a.cos(),
        y: radius * a.sin(),
        yaw: a + std::f64::consts::FRAC_PI_2,
    }
}

fn header(w: &mut CdrWriter, stamp: i64, frame: &str) {
    w.i32(stamp.div_euclid(1_000_000_000) as i32);
    w.u32(stamp.rem_euclid(1_000_000_000) as u32);
    w.string(frame);
}

fn pose7(w: &mut CdrWriter, p: [f64; 3], q: [f64; 4]) {
    for v in p.into_iter().chain(q) {
        w.f64(v);
    }
}

fn yaw_q(yaw: f64) -> [f64; 4] {
    [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()]
}

/// CDR of a `nav_msgs/msg/Odometry` with `pose` in `odom` of `base_link` (zero covariance
/// and twist).
pub fn encode_odometry(stamp: i64, pose: Pose2) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, stamp, "odom");
    w.string("base_link");
    pose7(&mut w, [pose.x, pose.y, 0.0], yaw_q(pose.yaw));
    for _ in 0..36 + 6 + 36 {
        w.f64(0.0);
    }
    w.finish()
}

/// CDR of a `tf2_msgs/msg/TFMessage` of `(parent, child, translation, quaternion)` entries.
pub fn encode_tf(stamp: i64, ts: &[(&str, &str, [f64; 3], [f64; 4])]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.u32(ts.len() as u32);
    for (parent, child, p, q) in ts {
        header(&mut w, stamp, parent);
        w.string(child);
        pose7(&mut w, *p, *q);
    }
    w.finish()
}

/// What goes into a drive bag.
#[derive(Clone, Debug)]
pub struct DriveBag {
    /// Camera frames: stamps (ns) on `/camera/image_raw` (`frame_id` `camera`).
    pub frame_stamps: Vec<i64>,
    /// Odometry rate (Hz) on `/odom` and `/tf` (`odom → base_link`), from the first frame's
    /// stamp to the last's.
    pub odom_hz: f64,
    /// Whether to write `/tf` and `/tf_static` (`base_link → camera`, the camera's pose).
    pub tf: bool,
    /// Odometry and `/tf` stop at this stamp (ns) when given (later frames have no pose).
    pub poses_until: Option<i64>,
}

/// Writes the drive of `pose(seconds since the first frame)` seen by `camera` over `scene`
/// as an MCAP bag at `path`.
pub fn write_drive_bag(
    path: &Path,
    scene: &GroundScene,
    camera: &Camera,
    bag: &DriveBag,
    pose: impl Fn(f64) -> Pose2,
) -> Result<()> {
    let werr = |e: mcap::McapError| Error::Other(format!("writing {}: {e}", path.display()));
    let f = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(f))
        .map_err(werr)?;
    let mut chan = |topic: &str, ty: &str| -> Result<u16> {
        let s = w.add_schema(ty, "ros2msg", b"").map_err(werr)?;
        w.add_channel(s, topic, "cdr", &Default::default())
            .map_err(werr)
    };
    let image = chan("/camera/image_raw", "sensor_msgs/msg/Image")?;
    let odom = chan("/odom", "nav_msgs/msg/Odometry")?;
    let tfc = chan("/tf", "tf2_msgs/msg/TFMessage")?;
    let tfs = chan("/tf_static", "tf2_msgs/msg/TFMessage")?;
    let (Some(&t0), Some(&t1)) = (bag.frame_stamps.first(), bag.frame_stamps.last()) else {
        return Err(Error::Input("a drive bag needs frames".into()));
    };
    let cam_q = matrix_to_quaternion(&camera.rotation);
    // Every message, then sorted by log time (its stamp).
    let mut msgs: Vec<(i64, u16, Option<usize>, Vec<u8>)> = Vec::new();
    if bag.tf {
        msgs.push((
            t0,
            tfs,
            None,
            encode_tf(t0, &[("base_link", "camera", camera.translation, cam_q)]),
        ));
    }
    let dt = (1e9 / bag.odom_hz.max(1e-3)) as i64;
    let mut t = t0;
    let end = bag.poses_until.unwrap_or(t1 + dt);
    while t <= end {
        let p = pose((t - t0) as f64 * 1e-9);
        msgs.push((t, odom, None, encode_odometry(t, p)));
        if bag.tf {
            msgs.push((
                t,
                tfc,
                None,
                encode_tf(t, &[("odom", "base_link", [p.x, p.y, 0.0], yaw_q(p.yaw))]),
            ));
        }
        t += dt;
    }
    for (k, &s) in bag.frame_stamps.iter().enumerate() {
        msgs.push((s, image, Some(k), Vec::new()));
    }
    msgs.sort_by_key(|m| (m.0, m.2.is_some()));
    for (seq, (t, ch, frame, data)) in msgs.into_iter().enumerate() {
        let data = match frame {
            Some(_) => {
                let img = scene.render(camera, pose((t - t0) as f64 * 1e-9))?;
                let h = Header {
                    stamp: Stamp {
                        sec: t.div_euclid(1_000_000_000) as i32,
                        nanosec: t.rem_euclid(1_000_000_000) as u32,
                    },
                    frame_id: "camera".into(),
                };
                super::write::encode_rgb8_image(&h, img.width, img.height, &img.data)
            }
            None => data,
        };
        let hdr = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: seq as u32,
            log_time: t.max(0) as u64,
            publish_time: t.max(0) as u64,
        };
        w.write_to_known_channel(&hdr, &data).map_err(werr)?;
    }
    w.finish().map_err(werr)?;
    Ok(())
}

/// The unit quaternion `[x, y, z, w]` of a rotation matrix (Shepperd's method).
pub fn matrix_to_quaternion(m: &[[f64; 3]; 3]) -> [f64; 4] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
            0.25 * s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[2][1] - m[1][2]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
            (m[0][2] - m[2][0]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
            (m[1][0] - m[0][1]) / s,
        ]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| v / n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::camera::{rotation_quaternion, rotation_rpy};

    #[test]
    fn quaternions_round_trip_and_the_render_sees_the_ground_ahead() {
        for (r, p, y) in [(0.0, 0.5, 0.0), (0.3, -1.2, 2.5), (3.0, 0.1, -3.0)] {
            let m = rotation_rpy(r, p, y);
            let back = rotation_quaternion(matrix_to_quaternion(&m)).unwrap();
            for i in 0..3 {
                for j in 0..3 {
                    assert!((m[i][j] - back[i][j]).abs() < 1e-12);
                }
            }
        }
        // two flat tiles: class 0 black, class 1 white, seeds at x = ±1
        let tile = |v: u8| Rgb8::new(4, 4, vec![v; 48]).unwrap();
        let scene = GroundScene {
            tiles: vec![tile(0), tile(255)],
            texel_m: 0.01,
            seeds: vec![([-1.0, 0.0], 0), ([1.0, 0.0], 1)],
        };
        let cam =
            Camera::pinhole(100.0, 100.0, 32.0, 24.0, (64, 48), 1.0, 45f64.to_radians()).unwrap();
        // facing +x from x = 0.5: the image centre looks at x = 1.5, deep in class 1
        let img = scene
            .render(
                &cam,
                Pose2 {
                    x: 0.5,
                    y: 0.0,
                    yaw: 0.0,
                },
            )
            .unwrap();
        assert_eq!(img.data[(24 * 64 + 32) * 3], 255);
        // facing −x: class 0
        let img = scene
            .render(
                &cam,
                Pose2 {
                    x: -0.5,
                    y: 0.0,
                    yaw: std::f64::consts::PI,
                },
            )
            .unwrap();
        assert_eq!(img.data[(24 * 64 + 32) * 3], 0);
    }
}
