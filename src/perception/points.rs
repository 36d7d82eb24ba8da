//! Point clouds: reading PCD (`pcd-rs`: ASCII, binary and LZF-compressed binary) and PLY
//! (`ply-rs-bw`: ASCII and binary), separating ground from obstacles, and writing the
//! labelled cloud.
//!
//! Points are in the robot frame (x forward, y left, z up, metres), the frame the camera pose
//! is given in.
//!
//! Ground separation: one plane fitted to the *lowest point of each 1-m cell* (x, y). Where
//! the ground is visible at all in a cell, its lowest point is ground — obstacles stand on
//! the ground, not under it — so these seeds are mostly ground; RANSAC rejects the seeds that
//! are not (a cell wholly covered by an obstacle's top, a pit, a stray return), and PCA on the
//! inliers refines the plane. A plane tilted more than 45° from level (normal·z < 0.707, the
//! uprightness test Patchwork++ uses) is refused. One plane matches the flat-ground model the
//! camera projection uses; per-bin planes (Patchwork++) would follow slopes and are the next
//! step. Points within `distance` of the plane are ground, points higher (up to
//! `max_height`) or lower are obstacles (lower: a hole or a drop is as lethal as a wall), and
//! points above `max_height` (overhangs the robot passes under) are ignored.

use crate::error::{Error, Result};
use std::io::Read;
use std::path::Path;

/// Most points a cloud may hold (bounds memory whatever a header claims).
pub const MAX_POINTS: usize = 20_000_000;

/// Reads a `.pcd` or `.ply` cloud's x, y, z. Non-finite points (PCL's NaN padding of
/// organised clouds) are dropped.
pub fn load(path: &Path) -> Result<Vec<[f32; 3]>> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    // The crates open the file themselves: check here that it is there, is a regular file
    // and is not absurdly large, so a missing file is reported as missing.
    if matches!(ext.as_deref(), Some("pcd" | "ply")) {
        crate::io::open_limited(path, &crate::io::POINT_CLOUD)?;
    }
    let pts = match ext.as_deref() {
        Some("pcd") => load_pcd(path)?,
        Some("ply") => load_ply(path)?,
        _ => {
            return Err(Error::Input(format!(
                "point cloud {}: expected a .pcd or .ply file",
                path.display()
            )))
        }
    };
    Ok(pts
        .into_iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect())
}

fn cloud_err(path: &Path, m: impl std::fmt::Display) -> Error {
    Error::Input(format!("point cloud {}: {m}", path.display()))
}

fn load_pcd(path: &Path) -> Result<Vec<[f32; 3]>> {
    let meta = pcd_rs::PcdMeta::from_path(path).map_err(|e| cloud_err(path, e))?;
    if meta.num_points as usize > MAX_POINTS {
        return Err(cloud_err(
            path,
            format!(
                "POINTS {} exceeds the limit of {MAX_POINTS}",
                meta.num_points
            ),
        ));
    }
    let idx = |n: &str| {
        meta.field_defs
            .iter()
            .position(|f| f.name == n && f.count == 1)
            .ok_or_else(|| cloud_err(path, format!("FIELDS has no scalar \"{n}\"")))
    };
    let (ix, iy, iz) = (idx("x")?, idx("y")?, idx("z")?);
    if meta.data == pcd_rs::DataKind::BinaryCompressed {
        check_compressed_sizes(path)?;
    }
    let reader = pcd_rs::DynReader::open(path).map_err(|e| cloud_err(path, e))?;
    let mut out = Vec::with_capacity((meta.num_points as usize).min(1 << 20));
    for (n, rec) in reader.enumerate() {
        if n >= MAX_POINTS {
            return Err(cloud_err(path, format!("more than {MAX_POINTS} points")));
        }
        let rec = rec.map_err(|e| cloud_err(path, format!("point {n}: {e}")))?;
        let get = |i: usize, name: &str| -> Result<f32> {
            use pcd_rs::Field as F;
            match rec.0.get(i) {
                Some(F::F32(v)) if v.len() == 1 => Ok(v[0]),
                Some(F::F64(v)) if v.len() == 1 => Ok(v[0] as f32),
                _ => Err(cloud_err(
                    path,
                    format!("field \"{name}\" must be a float (F 4 or F 8)"),
                )),
            }
        };
        out.push([get(ix, "x")?, get(iy, "y")?, get(iz, "z")?]);
    }
    Ok(out)
}

/// pcd-rs allocates the compressed block the header claims before reading it: check the
/// claim against the file's size first.
fn check_compressed_sizes(path: &Path) -> Result<()> {
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    let mut head = Vec::new();
    std::fs::File::open(path)
        .map_err(|e| Error::io(path, e))?
        .take(1 << 16)
        .read_to_end(&mut head)
        .map_err(|e| Error::io(path, e))?;
    let key = b"DATA binary_compressed";
    let at = head
        .windows(key.len())
        .position(|w| w == key)
        .ok_or_else(|| cloud_err(path, "DATA line not found in the first 64 KiB"))?;
    let nl = head[at..]
        .iter()
        .position(|&b| b == b'\n')
        .ok_or_else(|| cloud_err(path, "truncated after DATA"))?;
    let start = at + nl + 1;
    if head.len() < start + 8 {
        return Err(cloud_err(path, "truncated compressed block"));
    }
    let compressed = u32::from_le_bytes(head[start..start + 4].try_into().expect("4 bytes")) as u64;
    let raw = u32::from_le_bytes(head[start + 4..start + 8].try_into().expect("4 bytes")) as u64;
    if compressed > len - (start as u64 + 8) || raw > 64 * MAX_POINTS as u64 {
        return Err(cloud_err(
            path,
            format!("compressed block claims {compressed} bytes ({raw} uncompressed) but the file has {len}"),
        ));
    }
    Ok(())
}

#[derive(Default)]
struct Xyz {
    p: [f32; 3],
    set: [bool; 3],
}

impl ply_rs_bw::ply::PropertyAccess for Xyz {
    fn new() -> Self {
        Xyz::default()
    }
    fn set_property(
        &mut self,
        name: &str,
        prop: ply_rs_bw::ply::Property,
    ) -> ply_rs_bw::ply::PropertyAccessResult {
        use ply_rs_bw::ply::{Property as P, PropertyAccessResult as R};
        let k = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => return R::Ignored,
        };
        let v = match prop {
            P::Float(v) => v,
            P::Double(v) => v as f32,
            P::Char(v) => v as f32,
            P::UChar(v) => v as f32,
            P::Short(v) => v as f32,
            P::UShort(v) => v as f32,
            P::Int(v) => v as f32,
            P::UInt(v) => v as f32,
            _ => return R::UnsupportedType,
        };
        self.p[k] = v;
        self.set[k] = true;
        R::Set
    }
}

fn load_ply(path: &Path) -> Result<Vec<[f32; 3]>> {
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = ply_rs_bw::parser::Reader::new(std::io::BufReader::new(f));
    let parser = ply_rs_bw::parser::Parser::<Xyz>::new();
    let header = parser
        .read_header(&mut reader)
        .map_err(|e| cloud_err(path, e))?;
    if header.elements.get("vertex").is_none() {
        return Err(cloud_err(path, "no \"vertex\" element"));
    }
    for (name, def) in header.elements.iter() {
        if def.count > MAX_POINTS {
            return Err(cloud_err(
                path,
                format!(
                    "element \"{name}\" claims {} items (limit {MAX_POINTS})",
                    def.count
                ),
            ));
        }
        if name == "vertex" {
            for k in ["x", "y", "z"] {
                if !def.properties.contains_key(k) {
                    return Err(cloud_err(path, format!("vertex has no property \"{k}\"")));
                }
            }
            let v = parser
                .read_payload_for_element(&mut reader, def, &header)
                .map_err(|e| cloud_err(path, e))?;
            return Ok(v
                .into_iter()
                .filter(|p| p.set.iter().all(|&s| s))
                .map(|p| p.p)
                .collect());
        }
        // elements before the vertices are read past
        parser
            .read_payload_for_element(&mut reader, def, &header)
            .map_err(|e| cloud_err(path, e))?;
    }
    unreachable!("vertex element checked above")
}

/// Ground separation parameters (metres).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct GroundParams {
    /// Side of the cells whose lowest point seeds the plane fit.
    pub seed_cell: f32,
    /// Points closer than this to the plane are ground.
    pub distance: f32,
    /// Points higher than this above the plane are ignored (overhangs).
    pub max_height: f32,
    /// RANSAC iterations.
    pub iterations: usize,
}

impl Default for GroundParams {
    fn default() -> Self {
        GroundParams {
            seed_cell: 1.0,
            distance: 0.1,
            max_height: 2.0,
            iterations: 200,
        }
    }
}

/// A plane n·p + d = 0 with unit normal n pointing up.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Plane {
    /// Unit normal (z > 0).
    pub normal: [f64; 3],
    /// Offset.
    pub d: f64,
}

impl Plane {
    /// Signed height of `p` above the plane.
    pub fn height(&self, p: [f32; 3]) -> f64 {
        self.normal[0] * p[0] as f64
            + self.normal[1] * p[1] as f64
            + self.normal[2] * p[2] as f64
            + self.d
    }
}

/// What a point is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum PointKind {
    /// On the ground plane.
    Ground,
    /// Above or below it: lethal.
    Obstacle,
    /// Above `max_height`: ignored.
    Overhead,
}

/// The plane through three points with an upward unit normal, if they are not collinear.
fn plane3(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Option<Plane> {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let mut n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len < 1e-12 {
        return None;
    }
    if n[2] < 0.0 {
        n = n.map(|x| -x);
    }
    let n = n.map(|x| x / len);
    Some(Plane {
        normal: n,
        d: -(n[0] * a[0] + n[1] * a[1] + n[2] * a[2]),
    })
}

/// Least-squares plane (PCA: the covariance's smallest eigenvector) through `pts`.
fn pca_plane(pts: &[[f64; 3]]) -> Option<Plane> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let mut c = [0f64; 3];
    for p in pts {
        for k in 0..3 {
            c[k] += p[k] / n;
        }
    }
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    for p in pts {
        let d = nalgebra::Vector3::new(p[0] - c[0], p[1] - c[1], p[2] - c[2]);
        m += d * d.transpose();
    }
    let e = m.symmetric_eigen();
    let i = e.eigenvalues.imin();
    let v = e.eigenvectors.column(i);
    let mut nrm = [v[0], v[1], v[2]];
    if nrm[2] < 0.0 {
        nrm = nrm.map(|x| -x);
    }
    Some(Plane {
        normal: nrm,
        d: -(nrm[0] * c[0] + nrm[1] * c[1] + nrm[2] * c[2]),
    })
}

/// Fits the ground plane (see the module docs). Fewer than 3 seed cells, or no level plane
/// among them, is an error saying so.
pub fn fit_ground(points: &[[f32; 3]], p: &GroundParams) -> Result<Plane> {
    if !(p.seed_cell > 0.0 && p.distance > 0.0 && p.max_height > p.distance) {
        return Err(Error::Input(format!(
            "ground parameters {p:?}: need cell > 0, distance > 0, max height > distance"
        )));
    }
    let mut lowest: std::collections::HashMap<(i64, i64), [f32; 3]> =
        std::collections::HashMap::new();
    for q in points {
        let key = (
            (q[0] / p.seed_cell).floor() as i64,
            (q[1] / p.seed_cell).floor() as i64,
        );
        let e = lowest.entry(key).or_insert(*q);
        if q[2] < e[2] {
            *e = *q;
        }
    }
    let mut seeds: Vec<((i64, i64), [f64; 3])> = lowest
        .into_iter()
        .map(|(k, v)| (k, v.map(f64::from)))
        .collect();
    seeds.sort_by_key(|s| s.0);
    let seeds: Vec<[f64; 3]> = seeds.into_iter().map(|s| s.1).collect();
    if seeds.len() < 3 {
        return Err(Error::Input(format!(
            "point cloud: {} seed cell(s) of {} m — too few points to fit a ground plane",
            seeds.len(),
            p.seed_cell
        )));
    }
    let inliers = |pl: &Plane| -> Vec<[f64; 3]> {
        seeds
            .iter()
            .copied()
            .filter(|s| {
                (pl.normal[0] * s[0] + pl.normal[1] * s[1] + pl.normal[2] * s[2] + pl.d).abs()
                    < p.distance as f64
            })
            .collect()
    };
    let mut best: Option<(usize, Plane)> = None;
    let n = seeds.len() as u32;
    for it in 0..p.iterations as u32 {
        let pick = |k: u32| seeds[(crate::rng::hash4(0x9e37, it, k, 0) % n) as usize];
        let Some(pl) = plane3(pick(0), pick(1), pick(2)) else {
            continue;
        };
        if pl.normal[2] < 0.707 {
            continue;
        }
        let c = inliers(&pl).len();
        if best.is_none_or(|(b, _)| c > b) {
            best = Some((c, pl));
        }
    }
    let (_, pl) = best.ok_or_else(|| {
        Error::Input(
            "point cloud: no ground plane within 45° of level among the lowest points".into(),
        )
    })?;
    let refined = pca_plane(&inliers(&pl))
        .filter(|r| r.normal[2] >= 0.707)
        .unwrap_or(pl);
    Ok(refined)
}

/// Classifies each point against the ground plane.
pub fn classify(points: &[[f32; 3]], plane: &Plane, p: &GroundParams) -> Vec<PointKind> {
    points
        .iter()
        .map(|&q| {
            let h = plane.height(q);
            if h.abs() < p.distance as f64 {
                PointKind::Ground
            } else if h > p.max_height as f64 {
                PointKind::Overhead
            } else {
                PointKind::Obstacle
            }
        })
        .collect()
}

/// One labelled point for the output cloud.
#[derive(Clone, Copy, Debug)]
pub struct LabelledPoint {
    /// Position (robot frame).
    pub p: [f32; 3],
    /// What it is.
    pub kind: PointKind,
    /// Terrain class of the pixel it lands on (`None`: no class).
    pub label: Option<u8>,
    /// μ of that pixel's segment.
    pub friction: Option<f32>,
    /// OOD score of that pixel's segment.
    pub ood: Option<f32>,
    /// The cost it painted (255: none).
    pub cost: u8,
}

/// Writes `pts` as a binary little-endian PLY with `x y z` (float), `label` (uchar, 255 =
/// none), `friction`, `ood` (float, NaN = none), `kind` (uchar: 0 ground, 1 obstacle, 2
/// overhead) and `cost` (uchar, costmap_2d scale), atomically.
pub fn write_labelled_ply(path: &Path, pts: &[LabelledPoint], labels: &[String]) -> Result<()> {
    let mut out = Vec::with_capacity(64 * 8 + pts.len() * 23);
    let mut header = String::from("ply\nformat binary_little_endian 1.0\ncomment rsnet labelled cloud (robot frame, metres)\n");
    header.push_str(&format!("comment labels {}\n", labels.join(",")));
    header.push_str(
        "comment kind 0 ground 1 obstacle 2 overhead; label 255 none; friction/ood NaN none\n",
    );
    header.push_str(&format!("element vertex {}\n", pts.len()));
    for p in [
        "float x",
        "float y",
        "float z",
        "uchar label",
        "float friction",
        "float ood",
        "uchar kind",
        "uchar cost",
    ] {
        header.push_str(&format!("property {p}\n"));
    }
    header.push_str("end_header\n");
    out.extend_from_slice(header.as_bytes());
    for q in pts {
        for v in q.p {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.push(q.label.unwrap_or(255));
        out.extend_from_slice(&q.friction.unwrap_or(f32::NAN).to_le_bytes());
        out.extend_from_slice(&q.ood.unwrap_or(f32::NAN).to_le_bytes());
        out.push(match q.kind {
            PointKind::Ground => 0,
            PointKind::Obstacle => 1,
            PointKind::Overhead => 2,
        });
        out.push(q.cost);
    }
    crate::io::write_atomic(path, &out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tilted ground with a box on it and a few stray low returns.
    fn scene() -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for i in 0..60 {
            for j in 0..40 {
                let (x, y) = (i as f32 * 0.1, j as f32 * 0.1 - 2.0);
                v.push([x, y, 0.02 * x + 0.01 * ((i * 7 + j * 3) % 5) as f32 * 0.01]);
            }
        }
        for i in 0..10 {
            for j in 0..10 {
                v.push([3.0 + i as f32 * 0.05, j as f32 * 0.05, 0.5]);
            }
        }
        v.push([1.0, 1.0, -1.0]);
        v.push([2.0, 0.0, 3.5]);
        v
    }

    #[test]
    fn the_plane_follows_the_ground_and_sorts_points() {
        let pts = scene();
        let g = GroundParams::default();
        let pl = fit_ground(&pts, &g).unwrap();
        // slope 0.02: normal ∝ (−0.02, 0, 1)
        assert!((pl.normal[0] + 0.02).abs() < 2e-3, "{pl:?}");
        assert!(pl.normal[1].abs() < 2e-3, "{pl:?}");
        let k = classify(&pts, &pl, &g);
        let n = pts.len();
        assert_eq!(
            k[..2400]
                .iter()
                .filter(|&&k| k == PointKind::Ground)
                .count(),
            2400
        );
        assert!(k[2400..2500].iter().all(|&k| k == PointKind::Obstacle));
        assert_eq!(k[n - 2], PointKind::Obstacle, "a drop is an obstacle");
        assert_eq!(k[n - 1], PointKind::Overhead);
        assert!(fit_ground(&pts[..2], &g).is_err());
    }

    #[test]
    fn ply_round_trip_and_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let pts: Vec<LabelledPoint> = (0..5)
            .map(|i| LabelledPoint {
                p: [i as f32, -(i as f32), 0.5],
                kind: PointKind::Ground,
                label: Some(i as u8),
                friction: Some(0.5),
                ood: None,
                cost: 10,
            })
            .collect();
        let p = dir.path().join("c.ply");
        write_labelled_ply(&p, &pts, &["a".into()]).unwrap();
        let back = load(&p).unwrap();
        assert_eq!(back.len(), 5);
        assert_eq!(back[3], [3.0, -3.0, 0.5]);
        let bad = dir.path().join("bad.ply");
        std::fs::write(
            &bad,
            b"ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\nend_header\n",
        )
        .unwrap();
        assert!(load(&bad).is_err());
        let txt = dir.path().join("c.xyz");
        std::fs::write(&txt, b"1 2 3").unwrap();
        assert!(load(&txt).unwrap_err().to_string().contains(".pcd or .ply"));
    }
}
