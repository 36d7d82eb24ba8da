//! TF without ROS: `tf2_msgs/msg/TFMessage` and `nav_msgs/msg/Odometry` from CDR, and a
//! [`TfBuffer`] that keeps a short history per `(parent, child)` edge and answers "where is
//! frame B in frame A at time t" as tf2's `lookupTransform` does: edges chained through their
//! common ancestor (`odom → base_link → camera`), static edges (`/tf_static`) valid at any
//! time, dynamic ones interpolated to the stamp (translation linearly, rotation by slerp).
//! A lookup that cannot be answered says why ([`TfError`]): no path between the frames, a
//! stamp older than the edge's history, or newer than its latest transform.
//!
//! Conventions (as tf2): a transform of `parent → child` is the pose of the child frame in the
//! parent frame, so it maps a point given in child coordinates to parent coordinates:
//! `p_parent = R · p_child + t`. Stamps are nanoseconds since the epoch (`i64`).

use super::cdr::{CdrError, CdrReader};
use std::collections::{HashMap, VecDeque};

type R<T> = std::result::Result<T, CdrError>;

/// A rigid transform: rotation (unit quaternion `[x, y, z, w]`) then translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    /// Translation (m).
    pub translation: [f64; 3],
    /// Rotation, `[x, y, z, w]`, unit length.
    pub rotation: [f64; 4],
}

impl Default for Transform {
    fn default() -> Self {
        Transform::IDENTITY
    }
}

fn qmul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

fn qnorm(q: [f64; 4]) -> Option<[f64; 4]> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    (n.is_finite() && n > 1e-9).then(|| q.map(|v| v / n))
}

impl Transform {
    /// The identity.
    pub const IDENTITY: Transform = Transform {
        translation: [0.0; 3],
        rotation: [0.0, 0.0, 0.0, 1.0],
    };

    /// A transform from a translation and a quaternion (normalised; `None` when it cannot be,
    /// or when a value is not finite).
    pub fn new(translation: [f64; 3], rotation: [f64; 4]) -> Option<Transform> {
        if !translation.iter().all(|v| v.is_finite()) {
            return None;
        }
        qnorm(rotation).map(|rotation| Transform {
            translation,
            rotation,
        })
    }

    /// The planar pose `(x, y, yaw)`: a rotation about +z.
    pub fn planar(x: f64, y: f64, yaw: f64) -> Transform {
        Transform {
            translation: [x, y, 0.0],
            rotation: [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()],
        }
    }

    /// Rotates `v` (no translation).
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let m = self.matrix();
        [
            m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
            m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
        ]
    }

    /// Maps a point of the child frame into the parent frame.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = self.rotate(p);
        [
            r[0] + self.translation[0],
            r[1] + self.translation[1],
            r[2] + self.translation[2],
        ]
    }

    /// `self ∘ other`: for `self` = A→B and `other` = B→C, the transform A→C.
    pub fn then(&self, other: &Transform) -> Transform {
        Transform {
            translation: self.apply(other.translation),
            rotation: qnorm(qmul(self.rotation, other.rotation)).unwrap_or([0.0, 0.0, 0.0, 1.0]),
        }
    }

    /// The inverse (B→A for A→B).
    pub fn inverse(&self) -> Transform {
        let [x, y, z, w] = self.rotation;
        let inv = Transform {
            translation: [0.0; 3],
            rotation: [-x, -y, -z, w],
        };
        let t = inv.rotate(self.translation);
        Transform {
            translation: [-t[0], -t[1], -t[2]],
            rotation: inv.rotation,
        }
    }

    /// The rotation as a row-major 3×3 matrix (columns: the child's axes in the parent).
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        crate::perception::camera::rotation_quaternion(self.rotation).unwrap_or([
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ])
    }

    /// The heading: the yaw of the rotation's ZYX Euler angles (rad).
    pub fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.rotation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// The transform a fraction `s` of the way from `a` to `b` (0: a, 1: b): translation
    /// interpolated linearly, rotation by spherical linear interpolation on the shorter arc.
    pub fn interpolate(a: &Transform, b: &Transform, s: f64) -> Transform {
        let lerp = |p: f64, q: f64| p + (q - p) * s;
        let translation = std::array::from_fn(|i| lerp(a.translation[i], b.translation[i]));
        let (qa, mut qb) = (a.rotation, b.rotation);
        let mut dot: f64 = (0..4).map(|i| qa[i] * qb[i]).sum();
        if dot < 0.0 {
            qb = qb.map(|v| -v);
            dot = -dot;
        }
        let rotation = if dot > 0.9995 {
            qnorm(std::array::from_fn(|i| lerp(qa[i], qb[i]))).unwrap_or(qa)
        } else {
            let theta = dot.min(1.0).acos();
            let (wa, wb) = (
                ((1.0 - s) * theta).sin() / theta.sin(),
                (s * theta).sin() / theta.sin(),
            );
            qnorm(std::array::from_fn(|i| wa * qa[i] + wb * qb[i])).unwrap_or(qa)
        };
        Transform {
            translation,
            rotation,
        }
    }
}

/// One `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, PartialEq)]
pub struct StampedTransform {
    /// `header.frame_id`: the parent frame.
    pub parent: String,
    /// `child_frame_id`.
    pub child: String,
    /// `header.stamp`, ns since the epoch.
    pub stamp: i64,
    /// The child's pose in the parent.
    pub transform: Transform,
}

/// A ROS stamp as ns since the epoch.
pub fn stamp_ns(sec: i32, nanosec: u32) -> i64 {
    sec as i64 * 1_000_000_000 + nanosec as i64
}

fn header(r: &mut CdrReader, what: &str) -> R<(i64, String)> {
    let sec = r.i32(&format!("{what}.header.stamp.sec"))?;
    let nanosec = r.u32(&format!("{what}.header.stamp.nanosec"))?;
    let frame = r.string(&format!("{what}.header.frame_id"))?;
    Ok((stamp_ns(sec, nanosec), frame))
}

fn pose(r: &mut CdrReader, what: &str) -> R<Transform> {
    let mut v = [0.0; 7];
    for x in v.iter_mut() {
        *x = r.f64(what)?;
    }
    Transform::new([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]]).ok_or_else(|| {
        CdrError(format!(
            "{what}: not a transform (a value is not finite, or the quaternion is zero)"
        ))
    })
}

/// Decodes a `tf2_msgs/msg/TFMessage` (a sequence of `geometry_msgs/msg/TransformStamped`).
/// A transform with an empty frame id, the same parent and child, a non-finite value or a
/// zero quaternion makes the message an error naming the entry.
pub fn decode_tf_message(msg: &[u8]) -> R<Vec<StampedTransform>> {
    let mut r = CdrReader::new(msg)?;
    let n = r.u32("transforms")? as usize;
    // No allocation from the count: a message claiming more entries than it holds fails at
    // the first missing byte.
    let mut out = Vec::new();
    for i in 0..n {
        let what = format!("transforms[{i}]");
        let (stamp, parent) = header(&mut r, &what)?;
        let child = r.string(&format!("{what}.child_frame_id"))?;
        let transform = pose(&mut r, &format!("{what}.transform"))?;
        if parent.is_empty() || child.is_empty() || parent == child {
            return Err(CdrError(format!(
                "{what}: frames {parent:?} → {child:?}: both must be named and differ"
            )));
        }
        out.push(StampedTransform {
            parent,
            child,
            stamp,
            transform,
        });
    }
    Ok(out)
}

/// The pose of a `nav_msgs/msg/Odometry` as the transform `header.frame_id →
/// child_frame_id` (covariances and twist are not read).
pub fn decode_odometry(msg: &[u8]) -> R<StampedTransform> {
    let mut r = CdrReader::new(msg)?;
    let (stamp, parent) = header(&mut r, "odometry")?;
    let child = r.string("odometry.child_frame_id")?;
    let transform = pose(&mut r, "odometry.pose.pose")?;
    Ok(StampedTransform {
        parent,
        child,
        stamp,
        transform,
    })
}

/// Why a transform could not be looked up.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TfError {
    /// No chain of edges joins the two frames.
    Missing {
        /// The frame asked for the result in.
        target: String,
        /// The frame whose pose was asked for.
        source: String,
    },
    /// The stamp is older than the edge's history (by more than the tolerance).
    TooOld {
        /// The edge's child frame.
        child: String,
        /// The stamp asked for (ns).
        stamp: i64,
        /// The oldest stamp held (ns).
        oldest: i64,
    },
    /// The stamp is newer than the edge's latest transform (by more than the tolerance):
    /// tf2 does not extrapolate either.
    NotYet {
        /// The edge's child frame.
        child: String,
        /// The stamp asked for (ns).
        stamp: i64,
        /// The newest stamp held (ns).
        newest: i64,
    },
}

impl std::fmt::Display for TfError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TfError::Missing { target, source } => {
                write!(f, "no transform from {source:?} to {target:?}")
            }
            TfError::TooOld {
                child,
                stamp,
                oldest,
            } => write!(
                f,
                "transform of {child:?} at {stamp} ns is too old: the history starts at {oldest} ns"
            ),
            TfError::NotYet {
                child,
                stamp,
                newest,
            } => write!(
                f,
                "transform of {child:?} at {stamp} ns is not known yet: the latest is at {newest} ns"
            ),
        }
    }
}

impl std::error::Error for TfError {}

struct Edge {
    parent: String,
    is_static: bool,
    /// Sorted by stamp.
    history: VecDeque<(i64, Transform)>,
}

/// Transforms by edge, each child with one parent (as in tf2), with a bounded history.
pub struct TfBuffer {
    edges: HashMap<String, Edge>,
    /// History kept per dynamic edge, ns behind its newest transform.
    cache_ns: i64,
    /// At most this many transforms per edge.
    max_per_edge: usize,
    /// A stamp this close outside an edge's history takes its nearest transform.
    tolerance_ns: i64,
}

/// Longest chain of edges followed (a cycle in hostile input ends there).
const MAX_DEPTH: usize = 64;

impl TfBuffer {
    /// A buffer keeping `cache_s` seconds of history per dynamic edge (at most
    /// `max_per_edge` transforms), answering stamps up to `tolerance_s` outside the history
    /// with its nearest transform.
    pub fn new(cache_s: f64, max_per_edge: usize, tolerance_s: f64) -> TfBuffer {
        let ns = |s: f64| (s.max(0.0) * 1e9).min(i64::MAX as f64) as i64;
        TfBuffer {
            edges: HashMap::new(),
            cache_ns: ns(cache_s),
            max_per_edge: max_per_edge.max(2),
            tolerance_ns: ns(tolerance_s),
        }
    }

    /// Adds a transform (`is_static`: from `/tf_static`, valid at every stamp). A child given
    /// a new parent forgets the old one's history.
    pub fn insert(&mut self, t: StampedTransform, is_static: bool) {
        let e = self.edges.entry(t.child).or_insert_with(|| Edge {
            parent: t.parent.clone(),
            is_static,
            history: VecDeque::new(),
        });
        if e.parent != t.parent || e.is_static != is_static {
            e.parent = t.parent;
            e.is_static = is_static;
            e.history.clear();
        }
        if is_static {
            e.history.clear();
            e.history.push_back((t.stamp, t.transform));
            return;
        }
        let h = &mut e.history;
        let at = h.partition_point(|(s, _)| *s < t.stamp);
        if h.get(at).is_some_and(|(s, _)| *s == t.stamp) {
            h[at].1 = t.transform;
        } else {
            h.insert(at, (t.stamp, t.transform));
        }
        let newest = h.back().map_or(t.stamp, |x| x.0);
        while h.len() > self.max_per_edge
            || h.front()
                .is_some_and(|(s, _)| newest.saturating_sub(*s) > self.cache_ns)
        {
            h.pop_front();
        }
    }

    /// Adds every transform of a decoded `TFMessage`.
    pub fn insert_all(&mut self, ts: Vec<StampedTransform>, is_static: bool) {
        for t in ts {
            self.insert(t, is_static);
        }
    }

    /// Transforms held for `child`'s edge (0 when there is none).
    pub fn history_len(&self, child: &str) -> usize {
        self.edges.get(child).map_or(0, |e| e.history.len())
    }

    /// Whether `frame` is the child of an edge.
    pub fn has_frame(&self, frame: &str) -> bool {
        self.edges.contains_key(frame)
    }

    /// The edge `parent(child) → child` at `stamp`.
    fn edge_at(&self, child: &str, e: &Edge, stamp: i64) -> Result<Transform, TfError> {
        let h = &e.history;
        let (Some(first), Some(last)) = (h.front(), h.back()) else {
            return Err(TfError::Missing {
                target: e.parent.clone(),
                source: child.to_string(),
            });
        };
        if e.is_static {
            return Ok(last.1);
        }
        if stamp <= first.0 {
            return if first.0 - stamp <= self.tolerance_ns {
                Ok(first.1)
            } else {
                Err(TfError::TooOld {
                    child: child.to_string(),
                    stamp,
                    oldest: first.0,
                })
            };
        }
        if stamp >= last.0 {
            return if stamp - last.0 <= self.tolerance_ns {
                Ok(last.1)
            } else {
                Err(TfError::NotYet {
                    child: child.to_string(),
                    stamp,
                    newest: last.0,
                })
            };
        }
        let i = h.partition_point(|(s, _)| *s <= stamp);
        let (a, b) = (&h[i - 1], &h[i]);
        let s = (stamp - a.0) as f64 / (b.0 - a.0) as f64;
        Ok(Transform::interpolate(&a.1, &b.1, s))
    }

    /// `frame` and its ancestors, nearest first (stopping at a cycle or [`MAX_DEPTH`]).
    fn ancestors(&self, frame: &str) -> Vec<String> {
        let mut out = vec![frame.to_string()];
        while let Some(e) = self.edges.get(out.last().expect("not empty")) {
            if out.len() > MAX_DEPTH || out.contains(&e.parent) {
                break;
            }
            out.push(e.parent.clone());
        }
        out
    }

    /// The transform `chain[n] → chain[0]` at `stamp`, composing the edges in between.
    fn up_to(&self, chain: &[String], n: usize, stamp: i64) -> Result<Transform, TfError> {
        let mut acc = Transform::IDENTITY; // the frame reached → chain[0]
        for frame in &chain[..n] {
            let e = &self.edges[frame];
            acc = self.edge_at(frame, e, stamp)?.then(&acc);
        }
        Ok(acc)
    }

    /// The pose of `source` in `target` at `stamp` (maps `source` points to `target`
    /// coordinates), through their nearest common ancestor: only the edges on that path
    /// are read, so a static chain answers any stamp.
    pub fn lookup(&self, target: &str, source: &str, stamp: i64) -> Result<Transform, TfError> {
        if target == source {
            return Ok(Transform::IDENTITY);
        }
        let up_s = self.ancestors(source);
        let up_t = self.ancestors(target);
        for (i, anc) in up_s.iter().enumerate() {
            if let Some(j) = up_t.iter().position(|f| f == anc) {
                let a_to_s = self.up_to(&up_s, i, stamp)?;
                let a_to_t = self.up_to(&up_t, j, stamp)?;
                return Ok(a_to_t.inverse().then(&a_to_s));
            }
        }
        Err(TfError::Missing {
            target: target.to_string(),
            source: source.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::cdr::CdrWriter;

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() <= tol)
    }

    fn st(parent: &str, child: &str, stamp: i64, t: Transform) -> StampedTransform {
        StampedTransform {
            parent: parent.into(),
            child: child.into(),
            stamp,
            transform: t,
        }
    }

    #[test]
    fn interpolation_midpoint_is_half_the_translation_and_half_the_turn() {
        let mut b = TfBuffer::new(10.0, 100, 0.0);
        b.insert(
            st("odom", "base_link", 0, Transform::planar(0.0, 0.0, 0.0)),
            false,
        );
        b.insert(
            st(
                "odom",
                "base_link",
                1_000_000_000,
                Transform::planar(2.0, -4.0, 1.2),
            ),
            false,
        );
        let m = b.lookup("odom", "base_link", 500_000_000).unwrap();
        assert!(close(m.translation, [1.0, -2.0, 0.0], 1e-12), "{m:?}");
        assert!((m.yaw() - 0.6).abs() < 1e-12, "yaw {}", m.yaw());
        let q = b.lookup("odom", "base_link", 250_000_000).unwrap();
        assert!((q.yaw() - 0.3).abs() < 1e-12, "yaw {}", q.yaw());
        // slerp takes the short way round: from +170° to −170° through 180°
        let a = Transform::planar(0.0, 0.0, 170f64.to_radians());
        let c = Transform::planar(0.0, 0.0, -170f64.to_radians());
        let mid = Transform::interpolate(&a, &c, 0.5);
        assert!(
            (mid.yaw().abs() - std::f64::consts::PI).abs() < 1e-9,
            "{}",
            mid.yaw()
        );
    }

    #[test]
    fn chains_compose_static_and_dynamic_edges_and_invert() {
        let mut b = TfBuffer::new(10.0, 100, 0.0);
        // the camera 0.3 m ahead of and 1 m above base_link, turned left 90°
        b.insert(
            st(
                "base_link",
                "camera",
                0,
                Transform::new([0.3, 0.0, 1.0], [0.0, 0.0, 0.5f64.sqrt(), 0.5f64.sqrt()]).unwrap(),
            ),
            true,
        );
        for (t, x) in [(10, 0.0), (20, 2.0)] {
            b.insert(
                st(
                    "odom",
                    "base_link",
                    t * 1_000_000_000,
                    Transform::planar(x, 1.0, std::f64::consts::FRAC_PI_2),
                ),
                false,
            );
        }
        let t = b.lookup("odom", "camera", 15_000_000_000).unwrap();
        // base at (1, 1) facing +y: the camera is 0.3 m along +y, 1 m up, facing −x
        assert!(close(t.translation, [1.0, 1.3, 1.0], 1e-9), "{t:?}");
        assert!(close(t.rotate([1.0, 0.0, 0.0]), [-1.0, 0.0, 0.0], 1e-9));
        // a point 2 m in front of the camera
        assert!(close(t.apply([2.0, 0.0, 0.0]), [-1.0, 1.3, 1.0], 1e-9));
        // the other way round is the inverse
        let back = b.lookup("camera", "odom", 15_000_000_000).unwrap();
        assert!(close(
            back.apply(t.apply([0.4, -0.7, 2.0])),
            [0.4, -0.7, 2.0],
            1e-9
        ));
        // a static edge answers any stamp, the chain only within the dynamic history
        assert!(b.lookup("base_link", "camera", -5).is_ok());
        assert!(b.lookup("odom", "nowhere", 15_000_000_000).is_err());
    }

    #[test]
    fn too_old_and_not_yet_are_typed_and_the_history_is_bounded() {
        let mut b = TfBuffer::new(2.0, 1000, 0.05);
        for i in 0..=100 {
            // 10 Hz for 10 s
            b.insert(
                st(
                    "odom",
                    "base_link",
                    i * 100_000_000,
                    Transform::planar(i as f64, 0.0, 0.0),
                ),
                false,
            );
        }
        // only the last 2 s are kept: 21 transforms
        assert_eq!(b.history_len("base_link"), 21);
        match b.lookup("odom", "base_link", 5_000_000_000) {
            Err(TfError::TooOld { oldest, .. }) => assert_eq!(oldest, 8_000_000_000),
            other => panic!("{other:?}"),
        }
        match b.lookup("odom", "base_link", 10_100_000_000) {
            Err(TfError::NotYet { newest, .. }) => assert_eq!(newest, 10_000_000_000),
            other => panic!("{other:?}"),
        }
        // within the tolerance: the nearest transform
        let t = b.lookup("odom", "base_link", 10_040_000_000).unwrap();
        assert_eq!(t.translation[0], 100.0);
        assert!(matches!(
            b.lookup("odom", "camera", 9_000_000_000),
            Err(TfError::Missing { .. })
        ));
        let mut small = TfBuffer::new(100.0, 5, 0.0);
        for i in 0..50 {
            small.insert(st("a", "b", i, Transform::IDENTITY), false);
        }
        assert_eq!(small.history_len("b"), 5);
    }

    #[test]
    fn tf_message_and_odometry_decode_from_cdr() {
        let mut w = CdrWriter::new();
        w.u32(2);
        for (sec, parent, child, x) in [
            (3, "odom", "base_link", 1.5),
            (3, "base_link", "cam", -0.25),
        ] {
            w.i32(sec);
            w.u32(500);
            w.string(parent);
            w.string(child);
            for v in [x, 2.0, 0.5, 0.0, 0.0, 0.0, 2.0] {
                w.f64(v);
            }
        }
        let m = w.finish();
        let ts = decode_tf_message(&m).unwrap();
        assert_eq!(ts.len(), 2);
        assert_eq!(
            (ts[1].parent.as_str(), ts[1].child.as_str()),
            ("base_link", "cam")
        );
        assert_eq!(ts[0].stamp, 3_000_000_500);
        assert_eq!(ts[0].transform.translation, [1.5, 2.0, 0.5]);
        assert_eq!(ts[0].transform.rotation, [0.0, 0.0, 0.0, 1.0]); // normalised
                                                                    // truncated, or claiming more entries than it holds
        assert!(decode_tf_message(&m[..m.len() - 8]).is_err());
        let mut lie = m.clone();
        lie[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_tf_message(&lie).unwrap_err().0.contains("truncated"));
        // a zero quaternion is refused
        let mut w = CdrWriter::new();
        w.u32(1);
        w.i32(0);
        w.u32(0);
        w.string("a");
        w.string("b");
        for _ in 0..7 {
            w.f64(0.0);
        }
        assert!(decode_tf_message(&w.finish()).is_err());

        let mut w = CdrWriter::new();
        w.i32(7);
        w.u32(0);
        w.string("odom");
        w.string("base_link");
        for v in [4.0, 5.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
            w.f64(v);
        }
        for _ in 0..36 {
            w.f64(0.0);
        }
        let o = decode_odometry(&w.finish()).unwrap();
        assert_eq!(
            (o.parent.as_str(), o.child.as_str(), o.stamp),
            ("odom", "base_link", 7_000_000_000)
        );
        assert_eq!(o.transform.translation, [4.0, 5.0, 0.0]);
    }
}
