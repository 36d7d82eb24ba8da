//! A ROS 2 node (feature `ros2`; `rsnet ros2`): camera frames in, the perception pipeline's
//! cost map and label overlay out, and — given odometry and a goal — a velocity command from
//! the planner each control cycle. It speaks DDS through `ros2-client` (pure Rust, over
//! RustDDS), so no ROS installation is needed to build or run it.
//!
//! | direction | topic (default)        | type                              | QoS |
//! |-----------|------------------------|-----------------------------------|-----|
//! | in        | `--image-topic`        | `sensor_msgs/msg/Image` or `CompressedImage` | best effort, keep last 1 |
//! | in        | `--camera-info-topic`  | `sensor_msgs/msg/CameraInfo`      | best effort, keep last 1 |
//! | in        | `--odom-topic`         | `nav_msgs/msg/Odometry`           | best effort, keep last 1 |
//! | in        | `--goal-topic`         | `geometry_msgs/msg/PoseStamped`   | reliable, keep last 1 |
//! | out       | `/rsnet/costmap`       | `nav_msgs/msg/OccupancyGrid`      | reliable, transient local, keep last 1 |
//! | out       | `/rsnet/labels`        | `sensor_msgs/msg/Image` (`rgb8`)  | reliable, keep last 1 |
//! | out       | `/cmd_vel`             | `geometry_msgs/msg/Twist`         | reliable, keep last 1 |
//! | in (`tf`) | `/tf`, `/tf_static`    | `tf2_msgs/msg/TFMessage`          | best effort, keep last 100; reliable, transient local, keep last 100 |
//! | out (`terrain_map`) | `/rsnet/terrain_map` | `nav_msgs/msg/OccupancyGrid` (odometry frame) | reliable, transient local, keep last 1 |
//!
//! Best-effort subscriptions match both reliable and best-effort publishers (camera drivers
//! publish sensor data best effort); the goal is reliable as RViz publishes it; the cost map
//! is latched (transient local) as Nav2's maps are, so a late RViz still shows the last one.
//!
//! Each frame goes through [`pipeline::process_frame`] with the options the caller's
//! [`FramePerception`] gives (the CLI's are `rsnet map`'s), the grid is published with the
//! values of [`super::write::occupancy_cells`] (as `--write-bag` writes them) and the label
//! overlay of [`crate::perception::outputs::label_overlay`]. Only the newest frame is processed; frames
//! that arrive while one is being processed are dropped (and counted).
//!
//! Frames of reference: the cost map is in the robot's base frame at the moment the frame
//! was taken (x ahead, y left, as `rsnet map --camera` builds it), and the node has no TF: it
//! takes the newest odometry pose at the frame's arrival as that moment's pose, and carries
//! the current odometry pose and the goal (which must be in the odometry's frame, e.g.
//! `odom`) into the map's frame each control cycle. A goal off the grid is aimed at through
//! its nearest point on the grid; within the goal tolerance the command is zero.
//!
//! With [`NodeConfig::terrain_map`] the node remembers: each frame's ground evidence is
//! fused into a rolling [`TerrainMap`] in the odometry frame at the robot's pose at the
//! frame's stamp (`odom → base` from `/tf` when [`NodeConfig::tf`] and the tree has it, else
//! the odometry, interpolated from a 10 s history; see [`super::drive_map`]), the fused map
//! is published (latched, in the odometry frame) and the planner plans in it. With `tf`, the
//! camera's pose on the robot comes from `/tf` + `/tf_static` when they have the image's
//! frame. A frame with no pose at its stamp is left out of the map with a warning.

use super::drive_map::{DriveOptions, Poses};
use super::image_msg::{CameraIntrinsics, ImageKind};
use super::ros2_msgs as msg;
use super::tf::stamp_ns;
use crate::backend::BackendChoice;
use crate::engine::Engine;
use crate::perception::outputs::label_overlay;
use crate::perception::pipeline::{self, FrameOptions};
use crate::perception::session::MapSession;
use crate::perception::terrain_map::{FrameEvidence, TerrainMap, TerrainMapOptions};
use crate::planner::{self, CostMap, Planner, PlannerConfig, State};
use crate::preprocess::Rgb8;
use crate::{Error, Result};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, Publisher, QosProfile,
    Subscription,
};
use serde_json::json;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What turns a frame into [`pipeline::process_frame`]'s options, and the engine that runs
/// it: the CLI implements it with `rsnet map`'s arguments, so the node maps frames exactly
/// as `rsnet map` does.
pub trait FramePerception {
    /// The options for `image` (its camera, grid, segments…), with the newest `camera_info`
    /// intrinsics when the node subscribes to them. An [`Error::Input`] skips the frame.
    fn frame_options(
        &mut self,
        image: &Rgb8,
        camera_info: Option<&CameraIntrinsics>,
    ) -> Result<FrameOptions>;
    /// The engine the network runs on.
    fn engine(&mut self) -> &mut Engine;
}

/// `rsnet map`'s perception as the node's: a [`MapSession`] mapping each frame on an engine.
pub struct SessionPerception<'e> {
    /// The run's costs, crops and segmenter.
    pub session: MapSession,
    /// The engine the network runs on.
    pub engine: &'e mut Engine,
}

impl FramePerception for SessionPerception<'_> {
    fn frame_options(
        &mut self,
        image: &Rgb8,
        camera_info: Option<&CameraIntrinsics>,
    ) -> Result<FrameOptions> {
        let k = camera_info.map(CameraIntrinsics::frame_intrinsics);
        let proj = self
            .session
            .plan()
            .projection(image, "the frame", k.as_ref())?;
        Ok(self.session.frame_options(proj))
    }
    fn engine(&mut self) -> &mut Engine {
        self.engine
    }
}

/// Topics, rates and planner settings of the node.
#[derive(Clone, Debug)]
pub struct NodeConfig {
    /// Node name (no namespace: the node lives in `/`).
    pub name: String,
    /// DDS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// Camera frames.
    pub image_topic: String,
    /// `sensor_msgs/msg/Image` or `sensor_msgs/msg/CompressedImage`.
    pub image_kind: ImageKind,
    /// `sensor_msgs/msg/CameraInfo` whose intrinsics replace the camera's.
    pub camera_info_topic: Option<String>,
    /// `nav_msgs/msg/Odometry`.
    pub odom_topic: Option<String>,
    /// `geometry_msgs/msg/PoseStamped`, in the odometry's frame.
    pub goal_topic: Option<String>,
    /// Where the cost maps go.
    pub costmap_topic: String,
    /// Where the label overlays go.
    pub labels_topic: String,
    /// Where the velocity commands go.
    pub cmd_vel_topic: String,
    /// `frame_id` of the published grid; `None`: the image's `frame_id`.
    pub grid_frame: Option<String>,
    /// Control cycles a second (a plan and a Twist each, when there is a map, odometry and
    /// a goal); a new map also starts a cycle.
    pub control_hz: f64,
    /// Distance to the goal (m) under which the command is zero.
    pub goal_tolerance: f32,
    /// The planner.
    pub planner: PlannerConfig,
    /// Where the planner runs.
    pub planner_backend: BackendChoice,
    /// Stop after this many processed frames (and their control cycle); `None`: run until
    /// stopped.
    pub max_frames: Option<u64>,
    /// Subscribe `/tf` and `/tf_static`.
    pub tf: bool,
    /// Fuse the frames into a rolling terrain map in the odometry frame, publish it and plan
    /// in it (needs odometry or `tf`).
    pub terrain_map: Option<TerrainMapOptions>,
    /// Where the terrain map goes.
    pub terrain_map_topic: String,
    /// The odometry frame (the terrain map's) and the robot frame, as TF names them.
    pub frames: (String, String),
}

impl NodeConfig {
    /// Defaults around `image_topic`: raw images, no camera_info, odometry or goal, the
    /// `/rsnet/*` output topics and `/cmd_vel`, 10 Hz control, 0.25 m tolerance, the
    /// default planner on the CPU.
    pub fn new(image_topic: &str) -> NodeConfig {
        NodeConfig {
            name: "rsnet".into(),
            domain_id: 0,
            image_topic: image_topic.into(),
            image_kind: ImageKind::Raw,
            camera_info_topic: None,
            odom_topic: None,
            goal_topic: None,
            costmap_topic: super::write::COSTMAP_TOPIC.into(),
            labels_topic: super::write::LABELS_TOPIC.into(),
            cmd_vel_topic: CMD_VEL_TOPIC.into(),
            grid_frame: None,
            control_hz: 10.0,
            goal_tolerance: 0.25,
            planner: PlannerConfig::default(),
            planner_backend: BackendChoice::Cpu,
            max_frames: None,
            tf: false,
            terrain_map: None,
            terrain_map_topic: TERRAIN_MAP_TOPIC.into(),
            frames: ("odom".into(), "base_link".into()),
        }
    }
}

/// Default terrain map topic.
pub use super::write::TERRAIN_MAP_TOPIC;

/// Default velocity command topic.
pub const CMD_VEL_TOPIC: &str = "/cmd_vel";

/// What the node reports while it runs.
#[derive(Clone, Debug)]
pub enum NodeEvent {
    /// The node is up and subscribed: topics and QoS.
    Started(serde_json::Value),
    /// A frame was processed and published: its summary (stamp, segments, grid, timings).
    Frame(serde_json::Value),
    /// A velocity command was published: the control cycle's summary (command, planner
    /// cycle, pose and goal in the map's frame).
    Command(serde_json::Value),
    /// Something was skipped (a bad message, a goal in another frame, a plan that failed).
    Warning(String),
}

/// Counts of a run.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct NodeStats {
    /// Frames processed and published.
    pub frames: u64,
    /// Frames dropped because a newer one arrived first.
    pub dropped: u64,
    /// Messages that could not be used.
    pub bad: u64,
    /// Velocity commands published.
    pub commands: u64,
}

fn ros_err(what: &str, e: impl std::fmt::Debug) -> Error {
    Error::Other(format!("ROS 2: {what}: {e:?}"))
}

/// Best effort, volatile, keep last 1: what the node subscribes to sensor data with.
fn sensor_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::BestEffort)
        .history(History::KeepLast { depth: 1 })
}

fn reliable_qos(durability: Durability) -> QosProfile {
    QosProfile::publisher_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(100)),
        })
        .durability(durability)
        .history(History::KeepLast { depth: 1 })
}

struct Ros {
    node: ros2_client::Node,
}

impl Ros {
    fn topic(
        &self,
        name: &str,
        pkg: &str,
        ty: &str,
        qos: &QosProfile,
    ) -> Result<ros2_client::dds::rustdds::Topic> {
        let n = Name::parse(name).map_err(|e| ros_err(&format!("topic name {name:?}"), e))?;
        self.node
            .create_topic(&n, MessageTypeName::new(pkg, ty), qos)
            .map_err(|e| ros_err(&format!("topic {name}"), e))
    }

    fn subscribe<M: 'static + serde::de::DeserializeOwned>(
        &mut self,
        name: &str,
        pkg: &str,
        ty: &str,
        qos: QosProfile,
    ) -> Result<Subscription<M>> {
        let t = self.topic(name, pkg, ty, &qos)?;
        self.node
            .create_subscription(&t, Some(qos))
            .map_err(|e| ros_err(&format!("subscribing to {name}"), e))
    }

    fn publisher<M: serde::Serialize>(
        &mut self,
        name: &str,
        pkg: &str,
        ty: &str,
        qos: QosProfile,
    ) -> Result<Publisher<M>> {
        let t = self.topic(name, pkg, ty, &qos)?;
        self.node
            .create_publisher(&t, Some(qos))
            .map_err(|e| ros_err(&format!("publishing on {name}"), e))
    }
}

/// Every message waiting on `sub`, newest last; undecodable ones are warnings.
fn drain<M: 'static + serde::de::DeserializeOwned>(
    sub: &Subscription<M>,
    topic: &str,
    bad: &mut u64,
    report: &mut dyn FnMut(NodeEvent),
) -> Vec<M> {
    let mut out = Vec::new();
    loop {
        match sub.take() {
            Ok(Some((m, _))) => out.push(m),
            Ok(None) => return out,
            Err(e) => {
                *bad += 1;
                report(NodeEvent::Warning(format!(
                    "{topic}: a message could not be read ({e:?}); skipped"
                )));
            }
        }
    }
}

enum ImageSub {
    Raw(Subscription<msg::Image>),
    Compressed(Subscription<msg::CompressedImage>),
}

/// A received frame, not decoded yet (decoding waits until it is the newest).
enum RawFrame {
    Raw(msg::Image),
    Compressed(msg::CompressedImage),
}

impl RawFrame {
    fn header(&self) -> &msg::Header {
        match self {
            RawFrame::Raw(m) => &m.header,
            RawFrame::Compressed(m) => &m.header,
        }
    }
    fn decode(&self) -> std::result::Result<Rgb8, super::cdr::CdrError> {
        match self {
            RawFrame::Raw(m) => m.to_rgb(),
            RawFrame::Compressed(m) => m.to_rgb(),
        }
    }
}

/// The robot pose (x, y, heading) in the odometry frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Pose2 {
    x: f64,
    y: f64,
    theta: f64,
}

impl Pose2 {
    fn of(p: &msg::Pose) -> Pose2 {
        Pose2 {
            x: p.position.x,
            y: p.position.y,
            theta: p.orientation.yaw(),
        }
    }

    /// Point `(x, y)` of the odometry frame in this pose's frame.
    fn to_local(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.theta.sin_cos();
        let (dx, dy) = (x - self.x, y - self.y);
        (c * dx + s * dy, -s * dx + c * dy)
    }
}

/// A map with the odometry pose it was taken at.
struct AnchoredMap {
    map: CostMap,
    anchor: Pose2,
    /// The frame's stamp.
    stamp: msg::Time,
}

/// `(x, y)` moved onto the map (half a cell inside its edge) if it is off it.
fn onto_map(map: &CostMap, x: f32, y: f32) -> [f32; 2] {
    let [x0, x1, y0, y1] = map.extent();
    let m = map.resolution() * 0.5;
    [x.clamp(x0 + m, x1 - m), y.clamp(y0 + m, y1 - m)]
}

/// One control cycle's outcome.
struct Command {
    twist: msg::Twist,
    summary: serde_json::Value,
}

/// Plans from the newest odometry towards the goal on the anchored map.
fn control(
    planner: &mut dyn Planner,
    m: &AnchoredMap,
    odom: Pose2,
    goal: (f64, f64),
    tolerance: f32,
) -> Result<Command> {
    let dist = (goal.0 - odom.x).hypot(goal.1 - odom.y);
    if dist < tolerance as f64 {
        return Ok(Command {
            twist: msg::Twist::default(),
            summary: json!({"v": 0.0, "w": 0.0, "goal_reached": true, "distance_to_goal_m": dist}),
        });
    }
    let (x, y) = m.anchor.to_local(odom.x, odom.y);
    let theta = crate::planner::dynamics::wrap_angle((odom.theta - m.anchor.theta) as f32);
    let state = State {
        x: x as f32,
        y: y as f32,
        theta,
    };
    let (gx, gy) = m.anchor.to_local(goal.0, goal.1);
    let aim = onto_map(&m.map, gx as f32, gy as f32);
    let plan = planner.plan(state, aim)?;
    let c = plan.control;
    if !(c.v.is_finite() && c.w.is_finite()) {
        return Err(Error::Other(format!(
            "the planner gave a non-finite command {c:?}"
        )));
    }
    let mut twist = msg::Twist::default();
    twist.linear.x = c.v as f64;
    twist.angular.z = c.w as f64;
    Ok(Command {
        twist,
        summary: json!({
            "v": c.v, "w": c.w, "cycle": plan.cycle, "min_cost": plan.min_cost, "goal_reached": false,
            "distance_to_goal_m": dist, "state_in_map": state, "goal_in_map": [gx, gy],
            "aim": aim, "goal_on_map": aim == [gx as f32, gy as f32],
        }),
    })
}

const T_IMAGE: Token = Token(0);
const T_INFO: Token = Token(1);
const T_ODOM: Token = Token(2);
const T_GOAL: Token = Token(3);
const T_TF: Token = Token(4);
const T_TF_STATIC: Token = Token(5);

/// The terrain map the node fuses frames into, and where it goes.
struct Fusion {
    map: Option<TerrainMap>,
    opts: TerrainMapOptions,
    publisher: Publisher<msg::OccupancyGrid>,
}

/// Keep last `depth`, with `reliability` and `durability`.
fn tf_qos(static_: bool) -> QosProfile {
    let q = QosProfile::subscription_default().history(History::KeepLast { depth: 100 });
    if static_ {
        q.reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(100)),
        })
        .durability(Durability::TransientLocal)
    } else {
        q.reliability(Reliability::BestEffort)
    }
}

/// Runs the node until `stop` is set (or [`NodeConfig::max_frames`] frames are done),
/// reporting what it does to `report`.
pub fn run(
    cfg: &NodeConfig,
    perception: &mut dyn FramePerception,
    stop: &AtomicBool,
    mut report: impl FnMut(NodeEvent),
) -> Result<NodeStats> {
    if !(cfg.control_hz.is_finite() && cfg.control_hz > 0.0) {
        return Err(Error::Input(format!(
            "the control rate must be > 0 Hz (got {})",
            cfg.control_hz
        )));
    }
    if !(cfg.goal_tolerance.is_finite() && cfg.goal_tolerance >= 0.0) {
        return Err(Error::Input(format!(
            "the goal tolerance must be ≥ 0 m (got {})",
            cfg.goal_tolerance
        )));
    }
    cfg.planner.validate()?;
    if cfg.terrain_map.is_some() && !cfg.tf && cfg.odom_topic.is_none() {
        return Err(Error::Input(
            "a terrain map needs the robot's poses: odometry or /tf".into(),
        ));
    }
    let ctx = Context::with_options(ContextOptions::new().domain_id(cfg.domain_id))
        .map_err(|e| ros_err(&format!("DDS domain {}", cfg.domain_id), e))?;
    let node_name = NodeName::new("/", &cfg.name)
        .map_err(|e| ros_err(&format!("node name {:?}", cfg.name), e))?;
    let node = ctx
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| ros_err("creating the node", e))?;
    let mut ros = Ros { node };

    let mut images = match cfg.image_kind {
        ImageKind::Raw => {
            ImageSub::Raw(ros.subscribe(&cfg.image_topic, "sensor_msgs", "Image", sensor_qos())?)
        }
        ImageKind::Compressed => ImageSub::Compressed(ros.subscribe(
            &cfg.image_topic,
            "sensor_msgs",
            "CompressedImage",
            sensor_qos(),
        )?),
    };
    let mut info_sub: Option<Subscription<msg::CameraInfo>> = match &cfg.camera_info_topic {
        Some(t) => Some(ros.subscribe(t, "sensor_msgs", "CameraInfo", sensor_qos())?),
        None => None,
    };
    let mut odom_sub: Option<Subscription<msg::Odometry>> = match &cfg.odom_topic {
        Some(t) => Some(ros.subscribe(t, "nav_msgs", "Odometry", sensor_qos())?),
        None => None,
    };
    let mut goal_sub: Option<Subscription<msg::PoseStamped>> = match &cfg.goal_topic {
        Some(t) => Some(ros.subscribe(
            t,
            "geometry_msgs",
            "PoseStamped",
            reliable_qos(Durability::Volatile),
        )?),
        None => None,
    };
    let mut tf_subs: Vec<(Subscription<msg::TFMessage>, bool, &str)> = Vec::new();
    if cfg.tf {
        for (topic, st) in [("/tf", false), ("/tf_static", true)] {
            tf_subs.push((
                ros.subscribe(topic, "tf2_msgs", "TFMessage", tf_qos(st))?,
                st,
                topic,
            ));
        }
    }
    let mut fusion = match cfg.terrain_map {
        Some(opts) => {
            // checked now, not at the first frame
            TerrainMap::new(opts, 1)?;
            Some(Fusion {
                map: None,
                opts,
                publisher: ros.publisher(
                    &cfg.terrain_map_topic,
                    "nav_msgs",
                    "OccupancyGrid",
                    reliable_qos(Durability::TransientLocal),
                )?,
            })
        }
        None => None,
    };
    let drive = DriveOptions {
        odom_frame: cfg.frames.0.clone(),
        base_frame: cfg.frames.1.clone(),
        ..DriveOptions::default()
    };
    let mut poses = Poses::new(10.0, 1000, drive.tolerance_s);
    let grid_pub: Publisher<msg::OccupancyGrid> = ros.publisher(
        &cfg.costmap_topic,
        "nav_msgs",
        "OccupancyGrid",
        reliable_qos(Durability::TransientLocal),
    )?;
    let labels_pub: Publisher<msg::Image> = ros.publisher(
        &cfg.labels_topic,
        "sensor_msgs",
        "Image",
        reliable_qos(Durability::Volatile),
    )?;
    let twist_pub: Option<Publisher<msg::Twist>> =
        if cfg.goal_topic.is_some() && cfg.odom_topic.is_some() {
            Some(ros.publisher(
                &cfg.cmd_vel_topic,
                "geometry_msgs",
                "Twist",
                reliable_qos(Durability::Volatile),
            )?)
        } else {
            None
        };

    // Discovery, graph and parameter services run on the spinner; it stops when the node is
    // dropped.
    let spinner = ros
        .node
        .spinner()
        .map_err(|e| ros_err("starting the spinner", e))?;
    let spin = std::thread::Builder::new()
        .name("ros2-spinner".into())
        .spawn(move || pollster::block_on(spinner.spin()))
        .map_err(|e| Error::Other(format!("starting the ROS 2 spinner thread: {e}")))?;

    let mut poll = Poll::new().map_err(|e| ros_err("poll", e))?;
    {
        let reg = poll.registry();
        let r = match &mut images {
            ImageSub::Raw(s) => reg.register(s, T_IMAGE, Interest::READABLE),
            ImageSub::Compressed(s) => reg.register(s, T_IMAGE, Interest::READABLE),
        };
        r.map_err(|e| ros_err("registering the image subscription", e))?;
        for (s, t) in [
            (
                info_sub
                    .as_mut()
                    .map(|s| s as &mut dyn ros2_client::dds::rustdds::mio1::event::Source),
                T_INFO,
            ),
            (
                odom_sub
                    .as_mut()
                    .map(|s| s as &mut dyn ros2_client::dds::rustdds::mio1::event::Source),
                T_ODOM,
            ),
            (
                goal_sub
                    .as_mut()
                    .map(|s| s as &mut dyn ros2_client::dds::rustdds::mio1::event::Source),
                T_GOAL,
            ),
        ] {
            if let Some(s) = s {
                reg.register(s, t, Interest::READABLE)
                    .map_err(|e| ros_err("registering a subscription", e))?;
            }
        }
        for (s, st, _) in tf_subs.iter_mut() {
            reg.register(s, if *st { T_TF_STATIC } else { T_TF }, Interest::READABLE)
                .map_err(|e| ros_err("registering a TF subscription", e))?;
        }
    }
    report(NodeEvent::Started(json!({
        "node": cfg.name, "domain_id": cfg.domain_id,
        "subscribes": {
            "image": [cfg.image_topic, match cfg.image_kind { ImageKind::Raw => "sensor_msgs/msg/Image", ImageKind::Compressed => "sensor_msgs/msg/CompressedImage" }, "best effort, keep last 1"],
            "camera_info": cfg.camera_info_topic.as_ref().map(|t| json!([t, "sensor_msgs/msg/CameraInfo", "best effort, keep last 1"])),
            "odom": cfg.odom_topic.as_ref().map(|t| json!([t, "nav_msgs/msg/Odometry", "best effort, keep last 1"])),
            "goal": cfg.goal_topic.as_ref().map(|t| json!([t, "geometry_msgs/msg/PoseStamped", "reliable, keep last 1"])),
            "tf": cfg.tf.then(|| json!([["/tf", "tf2_msgs/msg/TFMessage", "best effort, keep last 100"], ["/tf_static", "tf2_msgs/msg/TFMessage", "reliable, transient local, keep last 100"]])),
        },
        "publishes": {
            "costmap": [cfg.costmap_topic, "nav_msgs/msg/OccupancyGrid", "reliable, transient local, keep last 1"],
            "labels": [cfg.labels_topic, "sensor_msgs/msg/Image", "reliable, keep last 1"],
            "cmd_vel": twist_pub.as_ref().map(|_| json!([cfg.cmd_vel_topic, "geometry_msgs/msg/Twist", "reliable, keep last 1"])),
            "terrain_map": fusion.as_ref().map(|_| json!([cfg.terrain_map_topic, "nav_msgs/msg/OccupancyGrid", "reliable, transient local, keep last 1", cfg.frames.0])),
        },
    })));

    let period = Duration::from_secs_f64(1.0 / cfg.control_hz);
    let mut stats = NodeStats::default();
    let mut intrinsics: Option<CameraIntrinsics> = None;
    let mut odom: Option<(Pose2, String)> = None;
    let mut goal: Option<(f64, f64)> = None;
    let mut map: Option<AnchoredMap> = None;
    let mut planner: Option<Box<dyn Planner>> = None;
    let mut next_control = Instant::now();
    let mut events = Events::with_capacity(16);
    let result = (|| -> Result<()> {
        while !stop.load(Ordering::Relaxed) {
            // Wake for new messages, the next control cycle, or at least every 100 ms to
            // look at `stop`.
            let wait = next_control
                .saturating_duration_since(Instant::now())
                .min(Duration::from_millis(100));
            poll.poll(&mut events, Some(wait))
                .map_err(|e| ros_err("poll", e))?;
            // Edge-triggered: take everything waiting on every subscription.
            if let Some(s) = &info_sub {
                let topic = cfg.camera_info_topic.as_deref().unwrap_or("");
                if let Some(m) = drain(s, topic, &mut stats.bad, &mut report).pop() {
                    match m.intrinsics() {
                        Ok(k) => intrinsics = Some(k),
                        Err(e) => {
                            stats.bad += 1;
                            report(NodeEvent::Warning(format!("{topic}: {e}; skipped")));
                        }
                    }
                }
            }
            for (s, st, topic) in &tf_subs {
                for m in drain(s, topic, &mut stats.bad, &mut report) {
                    match m.stamped() {
                        Ok(ts) => poses.add_tf(ts, *st),
                        Err(e) => {
                            stats.bad += 1;
                            report(NodeEvent::Warning(format!("{topic}: {e}; skipped")));
                        }
                    }
                }
            }
            if let Some(s) = &odom_sub {
                let topic = cfg.odom_topic.as_deref().unwrap_or("");
                for m in drain(s, topic, &mut stats.bad, &mut report) {
                    let p = Pose2::of(&m.pose.pose);
                    let o = m.pose.pose.orientation;
                    let t = super::tf::Transform::new(
                        [p.x, p.y, m.pose.pose.position.z],
                        [o.x, o.y, o.z, o.w],
                    );
                    match t.filter(|_| [p.x, p.y, p.theta].iter().all(|v| v.is_finite())) {
                        Some(transform) => {
                            poses.add_odometry(
                                super::tf::StampedTransform {
                                    parent: String::new(),
                                    child: String::new(),
                                    stamp: stamp_ns(m.header.stamp.sec, m.header.stamp.nanosec),
                                    transform,
                                },
                                &drive,
                            );
                            odom = Some((p, m.header.frame_id));
                        }
                        None => {
                            stats.bad += 1;
                            report(NodeEvent::Warning(format!(
                                "{topic}: the pose is not finite; skipped"
                            )));
                        }
                    }
                }
            }
            if let Some(s) = &goal_sub {
                let topic = cfg.goal_topic.as_deref().unwrap_or("");
                if let Some(m) = drain(s, topic, &mut stats.bad, &mut report).pop() {
                    let (x, y) = (m.pose.position.x, m.pose.position.y);
                    let odom_frame = odom.as_ref().map(|o| o.1.as_str()).unwrap_or("");
                    if !(x.is_finite() && y.is_finite()) {
                        stats.bad += 1;
                        report(NodeEvent::Warning(format!(
                            "{topic}: the goal is not finite; skipped"
                        )));
                    } else if !m.header.frame_id.is_empty()
                        && !odom_frame.is_empty()
                        && m.header.frame_id != odom_frame
                    {
                        stats.bad += 1;
                        report(NodeEvent::Warning(format!(
                            "{topic}: the goal is in frame {:?} but odometry is in {odom_frame:?} (the node has no TF); skipped",
                            m.header.frame_id
                        )));
                    } else {
                        goal = Some((x, y));
                    }
                }
            }
            let mut frames: Vec<RawFrame> = match &images {
                ImageSub::Raw(s) => drain(s, &cfg.image_topic, &mut stats.bad, &mut report)
                    .into_iter()
                    .map(RawFrame::Raw)
                    .collect(),
                ImageSub::Compressed(s) => drain(s, &cfg.image_topic, &mut stats.bad, &mut report)
                    .into_iter()
                    .map(RawFrame::Compressed)
                    .collect(),
            };
            if let Some(f) = frames.pop() {
                stats.dropped += frames.len() as u64;
                let stamp = f.header().stamp;
                let placed = Placement {
                    poses: &poses,
                    drive: &drive,
                    tf: cfg.tf,
                };
                match process(
                    cfg,
                    perception,
                    &f,
                    intrinsics.as_ref(),
                    &grid_pub,
                    &labels_pub,
                    &placed,
                    fusion.as_mut(),
                ) {
                    Ok((m, in_odom, s)) => {
                        stats.frames += 1;
                        if let Some(w) = s["terrain_map"]["skipped"].as_str() {
                            report(NodeEvent::Warning(format!("not in the terrain map: {w}")));
                        }
                        let origin = Pose2 {
                            x: 0.0,
                            y: 0.0,
                            theta: 0.0,
                        };
                        // the terrain map is in the odometry frame; a frame's map in the robot
                        // frame at the newest odometry
                        let anchor = if in_odom {
                            origin
                        } else {
                            odom.as_ref().map_or(origin, |o| o.0)
                        };
                        match planner.as_mut() {
                            Some(p) => p.set_costmap(&m)?,
                            None if twist_pub.is_some() => {
                                planner = Some(planner::new_planner(
                                    cfg.planner_backend,
                                    cfg.planner.clone(),
                                    &m,
                                )?)
                            }
                            None => {}
                        }
                        map = Some(AnchoredMap {
                            map: m,
                            anchor,
                            stamp,
                        });
                        report(NodeEvent::Frame(s));
                        next_control = Instant::now(); // a new map: plan on it now
                    }
                    Err(Error::Input(e)) => {
                        stats.bad += 1;
                        report(NodeEvent::Warning(format!(
                            "{}: {e}; skipped",
                            cfg.image_topic
                        )));
                    }
                    Err(e) => return Err(e),
                }
            }
            if Instant::now() >= next_control {
                next_control += period;
                if next_control < Instant::now() {
                    next_control = Instant::now() + period; // fell behind: don't burst
                }
                if let (Some(tp), Some(p), Some(m), Some((o, _)), Some(g)) =
                    (&twist_pub, planner.as_mut(), &map, &odom, goal)
                {
                    match control(p.as_mut(), m, *o, g, cfg.goal_tolerance) {
                        Ok(c) => {
                            tp.publish(c.twist).map_err(|e| {
                                ros_err(&format!("publishing on {}", cfg.cmd_vel_topic), e)
                            })?;
                            stats.commands += 1;
                            let mut s = c.summary;
                            s["stamp_of_map"] = json!(m.stamp);
                            report(NodeEvent::Command(s));
                        }
                        Err(e) => {
                            // Off the map or a failed plan: stop the robot rather than
                            // keep the last command.
                            tp.publish(msg::Twist::default()).map_err(|e| {
                                ros_err(&format!("publishing on {}", cfg.cmd_vel_topic), e)
                            })?;
                            stats.commands += 1;
                            report(NodeEvent::Warning(format!(
                                "control: {e}; published a zero command"
                            )));
                        }
                    }
                }
            }
            if cfg.max_frames.is_some_and(|n| stats.frames >= n) {
                break;
            }
        }
        Ok(())
    })();
    if let Some(tp) = &twist_pub {
        if stats.commands > 0 {
            // Leave the robot standing.
            let _ = tp.publish(msg::Twist::default());
        }
    }
    drop(images);
    drop(info_sub);
    drop(odom_sub);
    drop(goal_sub);
    drop(tf_subs);
    drop(fusion);
    drop(ros);
    let _ = spin.join();
    result.map(|()| stats)
}

/// What places a frame: the poses received, their frames, whether TF places the camera.
struct Placement<'a> {
    poses: &'a Poses,
    drive: &'a DriveOptions,
    tf: bool,
}

/// Decodes, maps and publishes one frame (and fuses it into the terrain map, publishing that
/// too); returns the cost map to plan in, whether it is in the odometry frame (the terrain
/// map) rather than the robot's at capture, and the summary.
#[allow(clippy::too_many_arguments)]
fn process(
    cfg: &NodeConfig,
    perception: &mut dyn FramePerception,
    f: &RawFrame,
    intrinsics: Option<&CameraIntrinsics>,
    grid_pub: &Publisher<msg::OccupancyGrid>,
    labels_pub: &Publisher<msg::Image>,
    placed: &Placement,
    fusion: Option<&mut Fusion>,
) -> Result<(CostMap, bool, serde_json::Value)> {
    let t0 = Instant::now();
    let header = f.header().clone();
    let image = f.decode().map_err(|e| Error::Input(e.to_string()))?;
    let mut opts = perception.frame_options(&image, intrinsics)?;
    let image_header: super::image_msg::Header = header.clone().into();
    if placed.tf {
        opts.projection =
            placed
                .poses
                .place_camera(placed.drive, opts.projection, &image_header)?;
    }
    let frame = pipeline::process_frame(perception.engine(), &image, &opts, |_, _| {})?;
    let overlay = label_overlay(&image, &frame.maps);
    let mut grid_header = header.clone();
    if let Some(g) = &cfg.grid_frame {
        grid_header.frame_id = g.clone();
    }
    let grid = msg::OccupancyGrid::of_costmap(grid_header, &frame.layers.cost);
    grid_pub
        .publish(grid)
        .map_err(|e| ros_err(&format!("publishing on {}", cfg.costmap_topic), e))?;
    labels_pub
        .publish(msg::Image::rgb8(
            header.clone(),
            image.width,
            image.height,
            overlay,
        ))
        .map_err(|e| ros_err(&format!("publishing on {}", cfg.labels_topic), e))?;
    let classified = frame
        .maps
        .segments
        .iter()
        .filter(|s| s.label.is_some())
        .count();
    let mut fused = serde_json::Value::Null;
    let mut plan_map = None;
    if let Some(fu) = fusion {
        let t = Instant::now();
        let stamp = stamp_ns(header.stamp.sec, header.stamp.nanosec);
        fused = match placed.poses.robot(placed.drive, stamp) {
            Err(e) => {
                // the planner keeps the map it has
                if let Some(tm) = &fu.map {
                    plan_map = Some(tm.cost_map(&opts.rules)?);
                }
                json!({"skipped": e.to_string()})
            }
            Ok(pose) => {
                let ev = FrameEvidence::from_frame(&frame)?;
                let tm = match &mut fu.map {
                    Some(m) => m,
                    None => fu.map.insert(TerrainMap::new(fu.opts, ev_classes(&frame))?),
                };
                let cells = tm.update(&ev, pose, stamp)?;
                let grid = tm.cost_map(&opts.rules)?;
                let h = msg::Header {
                    stamp: header.stamp,
                    frame_id: placed.drive.odom_frame.clone(),
                };
                fu.publisher
                    .publish(msg::OccupancyGrid::of_costmap(h, &grid))
                    .map_err(|e| ros_err(&format!("publishing on {}", cfg.terrain_map_topic), e))?;
                let s = json!({
                    "pose": [pose.x, pose.y, pose.yaw], "cells_fused": cells,
                    "labelled_cells": tm.labelled_cells(),
                    "known_cells": grid.data().iter().filter(|&&c| c != crate::planner::costmap::UNKNOWN).count(),
                    "origin": grid.origin(),
                    "width": grid.width(), "height": grid.height(),
                    "ms": t.elapsed().as_secs_f64() * 1e3,
                });
                plan_map = Some(grid);
                s
            }
        };
    }
    let summary = json!({
        "stamp": {"sec": header.stamp.sec, "nanosec": header.stamp.nanosec},
        "frame_id": header.frame_id,
        "width": image.width, "height": image.height,
        "segments": frame.maps.segments.len(),
        "classified": classified,
        "ood_fraction": frame.ood_fraction,
        "warnings": frame.warnings,
        "grid": {"width": frame.layers.cost.width(), "height": frame.layers.cost.height(),
                 "resolution": frame.layers.cost.resolution(), "origin": frame.layers.cost.origin()},
        "ms": {"segment": frame.ms.segment, "infer": frame.ms.infer, "fuse": frame.ms.fuse,
               "project": frame.ms.project, "total": t0.elapsed().as_secs_f64() * 1e3},
        "terrain_map": fused,
    });
    match plan_map {
        Some(m) => Ok((m, true, summary)),
        None => Ok((frame.layers.cost, false, summary)),
    }
}

/// The classes of a frame's weights.
fn ev_classes(frame: &pipeline::FrameResult) -> usize {
    frame.maps.labels.as_ref().map_or(0, Vec::len)
}
