//! `rsnet ros2`: the ROS 2 node of [`crate::ros::node`] (feature `ros2`), mapping each frame
//! with `rsnet map`'s perception arguments. Prints one JSON line per processed frame and per
//! velocity command on stdout; warnings on stderr.

#[cfg(feature = "ros2")]
pub use with_ros2::{run, Args};
#[cfg(not(feature = "ros2"))]
pub use without_ros2::{run, Args};

#[cfg(feature = "ros2")]
mod with_ros2 {
    use crate::cli::map::PerceptionArgs;
    use crate::error::{Error, Result};
    use crate::perception::session::MapSession;
    use crate::planner::PlannerConfig;
    use crate::ros::image_msg::ImageKind;
    use crate::ros::node::{self, NodeConfig, NodeEvent, SessionPerception, CMD_VEL_TOPIC};
    use crate::ros::write::{COSTMAP_TOPIC, LABELS_TOPIC};
    use std::sync::atomic::AtomicBool;

    /// Arguments of `rsnet ros2`.
    #[derive(clap::Args, Debug)]
    // The node writes no folder: `rsnet map`'s -o is not asked for.
    #[command(mut_arg("out", |a| a.required(false).default_value(".").hide(true)))]
    pub struct Args {
        #[command(flatten)]
        p: PerceptionArgs,
        /// Camera frames: sensor_msgs/msg/Image (or CompressedImage, see --compressed).
        #[arg(long, value_name = "TOPIC")]
        image_topic: String,
        /// The image topic carries sensor_msgs/msg/CompressedImage (JPEG/PNG). Default: when
        /// its name ends in /compressed.
        #[arg(long)]
        compressed: bool,
        /// sensor_msgs/msg/CameraInfo: the newest intrinsics replace --camera's (which still
        /// gives the pose).
        #[arg(long, value_name = "TOPIC", requires = "camera")]
        camera_info_topic: Option<String>,
        /// geometry_msgs/msg/PoseStamped goals, in the odometry's frame.
        #[arg(long, value_name = "TOPIC", requires = "odom_topic")]
        goal_topic: Option<String>,
        /// nav_msgs/msg/Odometry: the robot's pose.
        #[arg(long, value_name = "TOPIC", requires = "goal_topic")]
        odom_topic: Option<String>,
        /// Where the cost maps go (nav_msgs/msg/OccupancyGrid).
        #[arg(long, value_name = "TOPIC", default_value = COSTMAP_TOPIC)]
        costmap_topic: String,
        /// Where the label overlays go (sensor_msgs/msg/Image, rgb8).
        #[arg(long, value_name = "TOPIC", default_value = LABELS_TOPIC)]
        labels_topic: String,
        /// Where the velocity commands go (geometry_msgs/msg/Twist).
        #[arg(long, value_name = "TOPIC", default_value = CMD_VEL_TOPIC)]
        cmd_vel_topic: String,
        /// frame_id of the published grid (default: the image's frame_id).
        #[arg(long, value_name = "FRAME")]
        grid_frame: Option<String>,
        /// DDS domain (0..=232). Default: $ROS_DOMAIN_ID, else 0.
        #[arg(long, value_parser = clap::value_parser!(u16).range(0..=232))]
        domain_id: Option<u16>,
        /// Node name.
        #[arg(long, default_value = "rsnet")]
        node_name: String,
        /// Control cycles a second (each plans and publishes a Twist).
        #[arg(long, default_value_t = 10.0)]
        control_hz: f64,
        /// Planner samples K.
        #[arg(long, default_value_t = 1024)]
        samples: usize,
        /// Planner horizon T (steps of 0.05 s).
        #[arg(long, default_value_t = 100)]
        horizon: usize,
        /// Planner noise seed.
        #[arg(long, default_value_t = 0)]
        seed: u32,
        /// Exit after this many frames (default: run until interrupted).
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
        max_frames: Option<u64>,
        /// Subscribe /tf and /tf_static: the robot's pose (odom → base_link) and the camera's
        /// on it (base_link → the images' frame_id, when the tree has it).
        #[arg(long)]
        tf: bool,
        /// Fuse the frames into a rolling terrain map SIZE m across at RES m a cell in the
        /// odom frame, publish it on /rsnet/terrain_map and plan in it (needs --tf or odometry).
        #[arg(long, value_name = "SIZE,RES", num_args = 0..=1, default_missing_value = "40,0.1")]
        terrain_map: Option<String>,
        /// Robot limits and critics; `--goal-tolerance` is also the distance (m) within
        /// which the command is zero.
        #[command(flatten)]
        robot: crate::cli::robot_args::RobotArgs,
    }

    fn domain_id(arg: Option<u16>) -> Result<u16> {
        if let Some(d) = arg {
            return Ok(d);
        }
        match std::env::var("ROS_DOMAIN_ID") {
            Err(_) => Ok(0),
            Ok(s) if s.trim().is_empty() => Ok(0),
            Ok(s) => s
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|d| *d <= 232)
                .ok_or_else(|| {
                    Error::Input(format!(
                        "ROS_DOMAIN_ID is {s:?}: must be an integer 0..=232"
                    ))
                }),
        }
    }

    /// Runs `rsnet ros2`.
    pub fn run(a: Args) -> Result<()> {
        let plan = a.p.plan()?;
        let planner = a.robot.apply(PlannerConfig {
            samples: a.samples,
            horizon: a.horizon,
            seed: a.seed,
            ..PlannerConfig::default()
        });
        let cfg = NodeConfig {
            name: a.node_name.clone(),
            domain_id: domain_id(a.domain_id)?,
            image_topic: a.image_topic.clone(),
            image_kind: if a.compressed || a.image_topic.ends_with("/compressed") {
                ImageKind::Compressed
            } else {
                ImageKind::Raw
            },
            camera_info_topic: a.camera_info_topic.clone(),
            odom_topic: a.odom_topic.clone(),
            goal_topic: a.goal_topic.clone(),
            costmap_topic: a.costmap_topic.clone(),
            labels_topic: a.labels_topic.clone(),
            cmd_vel_topic: a.cmd_vel_topic.clone(),
            grid_frame: a.grid_frame.clone(),
            control_hz: a.control_hz,
            goal_tolerance: planner.goal_tolerance,
            planner,
            planner_backend: super::super::common::choice(a.p.engine.backend),
            max_frames: a.max_frames,
            tf: a.tf,
            terrain_map: match &a.terrain_map {
                None => None,
                Some(v) => {
                    let f: Vec<f32> = v.split(',').filter_map(|x| x.trim().parse().ok()).collect();
                    let [size_m, resolution] = f[..] else {
                        return Err(Error::Input(format!(
                            "--terrain-map {v:?}: expected SIZE,RES"
                        )));
                    };
                    Some(crate::perception::terrain_map::TerrainMapOptions {
                        size_m,
                        resolution,
                        ..Default::default()
                    })
                }
            },
            ..NodeConfig::new(&a.image_topic)
        };
        // Cheap checks before the weights load.
        cfg.planner.validate()?;
        let mut engine = a.p.engine.open()?;
        let mut session = SessionPerception {
            session: MapSession::new(plan, engine.weights())?,
            engine: &mut engine,
        };
        let stop = AtomicBool::new(false);
        let stats = node::run(&cfg, &mut session, &stop, |ev| match ev {
            NodeEvent::Started(v) => eprintln!("rsnet: ROS 2 node up: {v}"),
            NodeEvent::Frame(mut v) => {
                v["event"] = "frame".into();
                println!("{v}")
            }
            NodeEvent::Command(mut v) => {
                v["event"] = "command".into();
                println!("{v}")
            }
            NodeEvent::Warning(w) => eprintln!("rsnet: warning: {w}"),
        })?;
        eprintln!(
            "rsnet: {} frames processed, {} dropped (a newer one had arrived), {} messages skipped, {} commands published",
            stats.frames, stats.dropped, stats.bad, stats.commands
        );
        Ok(())
    }
}

#[cfg(not(feature = "ros2"))]
mod without_ros2 {
    use crate::error::{Error, Result};

    /// Arguments of `rsnet ros2` (this build has no ROS 2 node).
    #[derive(clap::Args, Debug)]
    pub struct Args {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        rest: Vec<String>,
    }

    /// Says how to get the node.
    pub fn run(_a: Args) -> Result<()> {
        Err(Error::Input(
            "this rsnet was built without the ROS 2 node: build it with `cargo build --release --features ros2`".into(),
        ))
    }
}
