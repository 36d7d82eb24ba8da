//! The ROS 2 node (`rsnet ros2`, feature `ros2`) against a second node of the same client
//! (ros2-client over RustDDS) in this test, on the machine's loopback in a DDS domain of its
//! own: the test publishes camera frames, odometry and a goal, and receives the cost map, the
//! label image and velocity commands. The grid must be `rsnet map`'s cost map of the same frame
//! in the written bag's OccupancyGrid values, and the first command the planner's on that map.

#![cfg(feature = "ros2")]

use ros2_client::dds::rustdds::no_key::SerializerAdapter;
use ros2_client::dds::rustdds::serialization::CDRSerializerAdapter;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, Publisher, QosProfile,
    Subscription,
};
use rsnet::planner::{CostMap, CpuPlanner, Planner, PlannerConfig, State};
use rsnet::preprocess::Rgb8;
use rsnet::ros::image_msg;
use rsnet::ros::ros2_msgs::{
    self as msg, CameraInfo, Header, Image, OccupancyGrid, Quaternion, Time,
};
use rsnet::ros::write::{encode_occupancy_grid, encode_rgb8_image};
use serde::Serialize;
use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const CAMERA: &str = "100,100,64,64,1.0,30";
const GROUND: &str = "-1,4,-2,2,0.1";
/// The perception arguments both `rsnet map` and the node get: a grid of four 64-px segments
/// (one per patch of the frame), seen by a pinhole 1 m up, pitched 30° down.
const PERCEPTION: [&str; 10] = [
    "--backend",
    "cpu",
    "--segmenter",
    "grid",
    "--cell",
    "64",
    "--camera",
    CAMERA,
    "--ground",
    GROUND,
];

/// A 128×128 frame of four validation patches (two terrains).
fn frame() -> Rgb8 {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/test_subset/img");
    let tiles: Vec<Rgb8> = [
        "asphalt_0014.png",
        "grass_0071.png",
        "grass_0071.png",
        "asphalt_0078.png",
    ]
    .iter()
    .map(|f| rsnet::preprocess::load_image(&root.join(f)).unwrap())
    .collect();
    let mut data = vec![0u8; 128 * 128 * 3];
    for (t, tile) in tiles.iter().enumerate() {
        let (ox, oy) = ((t % 2) * 64, (t / 2) * 64);
        for y in 0..64 {
            for x in 0..64 {
                let s = (y * tile.width + x) * 3;
                let d = ((oy + y) * 128 + ox + x) * 3;
                data[d..d + 3].copy_from_slice(&tile.data[s..s + 3]);
            }
        }
    }
    Rgb8::new(128, 128, data).unwrap()
}

fn qos(reliable: bool, durability: Durability) -> QosProfile {
    QosProfile::publisher_default()
        .reliability(if reliable {
            Reliability::Reliable {
                when_full: WhenFull::Wait(Duration::from_millis(100)),
            }
        } else {
            Reliability::BestEffort
        })
        .durability(durability)
        .history(History::KeepLast { depth: 4 })
}

struct Peer {
    node: ros2_client::Node,
}

impl Peer {
    fn topic(
        &self,
        name: &str,
        pkg: &str,
        ty: &str,
        q: &QosProfile,
    ) -> ros2_client::dds::rustdds::Topic {
        self.node
            .create_topic(
                &Name::parse(name).unwrap(),
                MessageTypeName::new(pkg, ty),
                q,
            )
            .unwrap()
    }
    fn publisher<M: serde::Serialize>(
        &mut self,
        name: &str,
        pkg: &str,
        ty: &str,
        q: QosProfile,
    ) -> Publisher<M> {
        let t = self.topic(name, pkg, ty, &q);
        self.node.create_publisher(&t, Some(q)).unwrap()
    }
    fn subscription<M: 'static + serde::de::DeserializeOwned>(
        &mut self,
        name: &str,
        pkg: &str,
        ty: &str,
        q: QosProfile,
    ) -> Subscription<M> {
        let t = self.topic(name, pkg, ty, &q);
        self.node.create_subscription(&t, Some(q)).unwrap()
    }
}

fn take_all<M: 'static + serde::de::DeserializeOwned>(s: &Subscription<M>, into: &mut Vec<M>) {
    while let Ok(Some((m, _))) = s.take() {
        into.push(m);
    }
}

#[test]
fn node_publishes_the_map_of_each_frame_and_the_planners_commands() {
    let dir = tempfile::tempdir().unwrap();
    let img = frame();
    let png = dir.path().join("frame.png");
    image::RgbImage::from_raw(128, 128, img.data.clone())
        .unwrap()
        .save(&png)
        .unwrap();
    // `rsnet map` of the same frame with the same perception arguments: the reference grid.
    let ref_dir = dir.path().join("ref");
    let o = Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .arg("map")
        .args(PERCEPTION)
        .arg("-o")
        .arg(&ref_dir)
        .arg(&png)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ref_map = CostMap::load(ref_dir.join("costmap.yaml")).unwrap();

    // A domain no other test run on this machine is likely to share.
    let domain = 100 + (std::process::id() % 120) as u16;
    let stderr_file = dir.path().join("node.stderr");
    let mut child = Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .arg("ros2")
        .args(PERCEPTION)
        .args([
            "--image-topic",
            "/test_cam/image_raw",
            "--odom-topic",
            "/odom",
            "--goal-topic",
            "/goal_pose",
            "--samples",
            "256",
            "--horizon",
            "40",
            "--control-hz",
            "20",
            "--max-frames",
            "3",
            "--domain-id",
        ])
        .arg(domain.to_string())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&stderr_file).unwrap())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let lines = std::thread::spawn(move || {
        std::io::BufReader::new(stdout)
            .lines()
            .map_while(|l| l.ok())
            .collect::<Vec<String>>()
    });

    let ctx = Context::with_options(ContextOptions::new().domain_id(domain)).unwrap();
    let node = ctx
        .new_node(
            NodeName::new("/", "rsnet_test_peer").unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .unwrap();
    let mut peer = Peer { node };
    let image_pub: Publisher<msg::Image> = peer.publisher(
        "/test_cam/image_raw",
        "sensor_msgs",
        "Image",
        qos(false, Durability::Volatile),
    );
    let odom_pub: Publisher<msg::Odometry> = peer.publisher(
        "/odom",
        "nav_msgs",
        "Odometry",
        qos(false, Durability::Volatile),
    );
    let goal_pub: Publisher<msg::PoseStamped> = peer.publisher(
        "/goal_pose",
        "geometry_msgs",
        "PoseStamped",
        qos(true, Durability::TransientLocal),
    );
    let grid_sub: Subscription<msg::OccupancyGrid> = peer.subscription(
        "/rsnet/costmap",
        "nav_msgs",
        "OccupancyGrid",
        qos(true, Durability::TransientLocal),
    );
    let labels_sub: Subscription<msg::Image> = peer.subscription(
        "/rsnet/labels",
        "sensor_msgs",
        "Image",
        qos(true, Durability::Volatile),
    );
    let twist_sub: Subscription<msg::Twist> = peer.subscription(
        "/cmd_vel",
        "geometry_msgs",
        "Twist",
        qos(true, Durability::Volatile),
    );
    let spinner = peer.node.spinner().unwrap();
    std::thread::spawn(move || pollster::block_on(spinner.spin()));

    let header = |sec: i32, frame: &str| msg::Header {
        stamp: msg::Time { sec, nanosec: 5 },
        frame_id: frame.into(),
    };
    let odom = msg::Odometry {
        header: header(0, "odom"),
        child_frame_id: "base_link".into(),
        pose: msg::PoseWithCovariance {
            pose: msg::Pose::default(),
            covariance: [0.0; 36],
        },
        twist: msg::TwistWithCovariance {
            twist: msg::Twist::default(),
            covariance: [0.0; 36],
        },
    };
    let goal = msg::PoseStamped {
        header: header(0, "odom"),
        pose: msg::Pose {
            position: msg::Point {
                x: 2.0,
                y: 0.5,
                z: 0.0,
            },
            orientation: msg::Quaternion::default(),
        },
    };
    let (mut grids, mut labels, mut twists) = (Vec::new(), Vec::new(), Vec::new());
    let start = Instant::now();
    let mut sent = 0i32;
    let mut last_image = Instant::now() - Duration::from_secs(1);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(150) {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "the node did not finish in 150 s (DDS discovery on this machine's loopback?); \
                 {} grids, {} commands received; its stderr:\n{}",
                grids.len(),
                twists.len(),
                std::fs::read_to_string(&stderr_file).unwrap_or_default()
            );
        }
        let _ = odom_pub.publish(odom.clone());
        let _ = goal_pub.publish(goal.clone());
        if last_image.elapsed() > Duration::from_millis(700) {
            let m = msg::Image::rgb8(header(200 + sent, "camera"), 128, 128, img.data.clone());
            let _ = image_pub.publish(m);
            sent += 1;
            last_image = Instant::now();
        }
        take_all(&grid_sub, &mut grids);
        take_all(&labels_sub, &mut labels);
        take_all(&twist_sub, &mut twists);
        std::thread::sleep(Duration::from_millis(50));
    };
    // What was in flight when the node stopped.
    std::thread::sleep(Duration::from_millis(500));
    take_all(&grid_sub, &mut grids);
    take_all(&labels_sub, &mut labels);
    take_all(&twist_sub, &mut twists);
    let stderr = std::fs::read_to_string(&stderr_file).unwrap();
    assert!(status.success(), "{stderr}");
    assert!(stderr.contains("3 frames processed"), "{stderr}");
    let lines: Vec<serde_json::Value> = lines
        .join()
        .unwrap()
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let frames: Vec<&serde_json::Value> = lines.iter().filter(|l| l["event"] == "frame").collect();
    let commands: Vec<&serde_json::Value> =
        lines.iter().filter(|l| l["event"] == "command").collect();
    assert_eq!(frames.len(), 3, "{lines:?}");
    eprintln!(
        "received {} grids, {} label images, {} commands; the node printed {} commands",
        grids.len(),
        labels.len(),
        twists.len(),
        commands.len()
    );

    // The grid: rsnet map's cost map of the frame, in the written bag's values.
    assert!(!grids.is_empty(), "no OccupancyGrid received; {stderr}");
    let want = rsnet::ros::write::occupancy_cells(&ref_map);
    for g in &grids {
        assert_eq!((g.info.width, g.info.height), (50, 40));
        assert_eq!(g.info.resolution, 0.1);
        assert_eq!(
            (g.info.origin.position.x, g.info.origin.position.y),
            (-1.0f32 as f64, -2.0f32 as f64)
        );
        assert_eq!(g.header.frame_id, "camera");
        assert!((200..200 + sent).contains(&g.header.stamp.sec));
        assert!(g.data == want, "the node's grid is not rsnet map's");
    }
    assert!(
        want.iter().any(|&v| v >= 0),
        "the reference map is all unknown"
    );
    // The label overlay: the frame's size, rgb8.
    assert!(!labels.is_empty(), "no label image received");
    for l in &labels {
        assert_eq!((l.width, l.height, l.step), (128, 128, 384));
        assert_eq!((l.encoding.as_str(), l.data.len()), ("rgb8", 128 * 128 * 3));
    }

    // Commands: finite, within the limits, each one the node printed.
    assert!(!twists.is_empty(), "no Twist received; {stderr}");
    assert!(!commands.is_empty());
    let cfg = PlannerConfig {
        samples: 256,
        horizon: 40,
        seed: 0,
        ..PlannerConfig::default()
    };
    for t in &twists {
        let (v, w) = (t.linear.x, t.angular.z);
        assert!(v.is_finite() && w.is_finite(), "{t:?}");
        assert!(v.abs() <= cfg.v_max as f64 + 1e-6 && w.abs() <= cfg.w_max as f64 + 1e-6);
        assert_eq!(
            (t.linear.y, t.linear.z, t.angular.x, t.angular.y),
            (0.0, 0.0, 0.0, 0.0)
        );
        // the last one is the zero command the node leaves the robot with
        let printed = commands.iter().any(|c| {
            c["v"].as_f64() == Some(v as f32 as f64) && c["w"].as_f64() == Some(w as f32 as f64)
        });
        assert!(printed || (v, w) == (0.0, 0.0), "{t:?} was not printed");
    }
    // The first planning cycle is the planner's on rsnet map's grid from the odometry pose
    // (the map's origin: the odometry has not moved) towards the goal, which lies on the grid.
    let first = commands.iter().find(|c| c["cycle"] == 0).expect("cycle 0");
    assert_eq!(first["goal_on_map"], true);
    assert_eq!(first["state_in_map"]["x"], 0.0);
    assert_eq!(first["state_in_map"]["theta"], 0.0);
    let mut planner = CpuPlanner::new(cfg, &ref_map).unwrap();
    let plan = planner
        .plan(
            State {
                x: 0.0,
                y: 0.0,
                theta: 0.0,
            },
            [2.0, 0.5],
        )
        .unwrap();
    assert_eq!(first["v"].as_f64(), Some(plan.control.v as f64), "{first}");
    assert_eq!(first["w"].as_f64(), Some(plan.control.w as f64), "{first}");
}

// The message structs against the bag writer's CDR, byte for byte.

/// What ros2-client puts on the wire for `m` (after the 4-byte encapsulation header).
fn wire<M: Serialize>(m: &M) -> Vec<u8> {
    <CDRSerializerAdapter<M> as SerializerAdapter<M>>::to_bytes(m)
        .unwrap()
        .to_vec()
}

fn header() -> Header {
    Header {
        stamp: Time {
            sec: 12,
            nanosec: 345,
        },
        frame_id: "base_link".into(),
    }
}

#[test]
fn occupancy_grid_bytes_are_the_bag_writers() {
    let mut map = CostMap::new(5, 3, 0.1, [-0.2, 1.5]).unwrap();
    for (i, c) in map.data_mut().iter_mut().enumerate() {
        *c = [0u8, 1, 100, 252, 253, 254, 255][i % 7];
    }
    let h = header();
    let grid = OccupancyGrid::of_costmap(h.clone(), &map);
    let bag = encode_occupancy_grid(
        &(h.into()),
        image_msg::Stamp {
            sec: 12,
            nanosec: 345,
        },
        &map,
    );
    // The bag's CDR carries the encapsulation header (CDR little-endian) first.
    assert_eq!(&bag[..4], &[0, 1, 0, 0]);
    assert_eq!(wire(&grid), bag[4..].to_vec());
    assert_eq!(grid.data[..7], [0, 1, 39, 98, 99, 100, -1]);
}

#[test]
fn image_bytes_are_the_bag_writers_and_decode_back() {
    let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
    let h = header();
    let img = Image::rgb8(h.clone(), 4, 3, rgb.clone());
    let bag = encode_rgb8_image(&(h.clone().into()), 4, 3, &rgb);
    assert_eq!(wire(&img), bag[4..].to_vec());
    assert_eq!(img.to_rgb().unwrap().data, rgb);
    // The bag reader decodes what the node would publish.
    let f = image_msg::decode_image(&bag).unwrap();
    assert_eq!(f.image.data, rgb);
}

#[test]
fn camera_info_layout_and_yaw() {
    let mut info = CameraInfo {
        header: header(),
        height: 480,
        width: 640,
        distortion_model: "plumb_bob".into(),
        d: vec![0.1, -0.2, 0.0, 0.0, 0.0],
        k: [500.0, 0.0, 320.0, 0.0, 501.0, 240.0, 0.0, 0.0, 1.0],
        ..Default::default()
    };
    info.r[0] = 1.0;
    info.p[11] = 7.0;
    // The bag reader's CameraInfo decoder reads the node's layout.
    let mut bytes = vec![0, 1, 0, 0];
    bytes.extend(wire(&info));
    let k = image_msg::decode_camera_info(&bytes).unwrap();
    assert_eq!(k, info.intrinsics().unwrap());
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (500.0, 501.0, 320.0, 240.0));
    for yaw in [-3.0, -1.0, 0.0, 0.5, 2.9] {
        assert!((Quaternion::from_yaw(yaw).yaw() - yaw).abs() < 1e-12);
    }
}

#[test]
fn bad_node_arguments_are_clear_errors() {
    let run = |args: &[&str], env: Option<(&str, &str)>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_rsnet"));
        c.current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(["ros2", "--backend", "cpu", "--max-frames", "1"])
            .args(args);
        if let Some((k, v)) = env {
            c.env(k, v);
        }
        let o = c.output().unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (code, e) = run(&["--image-topic", "/cam", "--control-hz", "0"], None);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("rsnet: error:") && e.contains("control rate"),
        "{e}"
    );
    let (code, e) = run(&["--image-topic", "/cam"], Some(("ROS_DOMAIN_ID", "seven")));
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("ROS_DOMAIN_ID is \"seven\""), "{e}");
    let (code, e) = run(
        &["--image-topic", "/cam//image"],
        Some(("ROS_DOMAIN_ID", "231")),
    );
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("rsnet: error: ROS 2: topic name \"/cam//image\""),
        "{e}"
    );
    // A goal needs odometry (and the other way round): a usage error.
    let (code, e) = run(&["--image-topic", "/cam", "--goal-topic", "/goal"], None);
    assert_eq!(code, Some(2), "{e}");
}

/// A late subscriber's QoS for the latched terrain map.
fn latched() -> QosProfile {
    qos(true, Durability::TransientLocal)
}

#[test]
fn node_fuses_frames_placed_by_tf_into_a_terrain_map_in_odom() {
    use rsnet::ros::drive_sim::{circle, matrix_to_quaternion, GroundScene};
    let labels = rsnet::weights::load_default().unwrap().meta.labels.unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/test_subset");
    let scene = GroundScene::of_subset(&root, &labels).unwrap();
    let cam = rsnet::ros::drive_sim::drive_camera().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let domain = 100 + ((std::process::id() + 61) % 120) as u16;
    let stderr_file = dir.path().join("node.stderr");
    // --camera is placed wrong on purpose (1.5 m up, pitched 10°: it would see the ground
    // only beyond 2.1 m, a strip of the 2.5 m grid); /tf_static's pose (1 m, 50°) must win
    let mut child = Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .arg("ros2")
        .args([
            "--backend",
            "cpu",
            "--camera",
            "500,500,320,240,1.5,10",
            "--ground",
            "2.5,2,0.05",
            "--image-topic",
            "/drive_cam/image_raw",
            "--tf",
            "--terrain-map",
            "24,0.1",
            "--max-frames",
            "4",
            "--domain-id",
        ])
        .arg(domain.to_string())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&stderr_file).unwrap())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let lines = std::thread::spawn(move || {
        std::io::BufReader::new(stdout)
            .lines()
            .map_while(|l| l.ok())
            .collect::<Vec<String>>()
    });
    let ctx = Context::with_options(ContextOptions::new().domain_id(domain)).unwrap();
    let node = ctx
        .new_node(
            NodeName::new("/", "rsnet_tf_peer").unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .unwrap();
    let mut peer = Peer { node };
    let image_pub: Publisher<msg::Image> = peer.publisher(
        "/drive_cam/image_raw",
        "sensor_msgs",
        "Image",
        qos(false, Durability::Volatile),
    );
    let tf_pub: Publisher<msg::TFMessage> = peer.publisher(
        "/tf",
        "tf2_msgs",
        "TFMessage",
        qos(true, Durability::Volatile),
    );
    let static_pub: Publisher<msg::TFMessage> =
        peer.publisher("/tf_static", "tf2_msgs", "TFMessage", latched());
    let map_sub: Subscription<msg::OccupancyGrid> =
        peer.subscription("/rsnet/terrain_map", "nav_msgs", "OccupancyGrid", latched());
    let spinner = peer.node.spinner().unwrap();
    std::thread::spawn(move || pollster::block_on(spinner.spin()));

    let q = matrix_to_quaternion(&cam.rotation);
    let tf =
        |sec: i32, parent: &str, child: &str, t: [f64; 3], q: [f64; 4]| msg::TransformStamped {
            header: msg::Header {
                stamp: msg::Time { sec, nanosec: 0 },
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: msg::Transform {
                translation: msg::Vector3 {
                    x: t[0],
                    y: t[1],
                    z: t[2],
                },
                rotation: Quaternion {
                    x: q[0],
                    y: q[1],
                    z: q[2],
                    w: q[3],
                },
            },
        };
    let camera_static = msg::TFMessage {
        transforms: vec![tf(0, "base_link", "camera", cam.translation, q)],
    };
    let mut grids = Vec::new();
    let start = Instant::now();
    let mut k = 0i32;
    let mut last = Instant::now() - Duration::from_secs(5);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(150) {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "the node did not finish in 150 s; {} maps received; its stderr:\n{}",
                grids.len(),
                std::fs::read_to_string(&stderr_file).unwrap_or_default()
            );
        }
        let _ = static_pub.publish(camera_static.clone());
        if last.elapsed() > Duration::from_millis(900) {
            // the robot's pose at second k of the circle drive, then the frame it saw
            let p = circle(3.0, 24.0, k as f64);
            let yaw = [0.0, 0.0, (p.yaw / 2.0).sin(), (p.yaw / 2.0).cos()];
            let _ = tf_pub.publish(msg::TFMessage {
                transforms: vec![tf(100 + k, "odom", "base_link", [p.x, p.y, 0.0], yaw)],
            });
            std::thread::sleep(Duration::from_millis(50));
            let img = scene.render(&cam, p).unwrap();
            let h = msg::Header {
                stamp: msg::Time {
                    sec: 100 + k,
                    nanosec: 0,
                },
                frame_id: "camera".into(),
            };
            let _ = image_pub.publish(msg::Image::rgb8(h, 640, 480, img.data));
            k += 1;
            last = Instant::now();
        }
        take_all(&map_sub, &mut grids);
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_millis(500));
    take_all(&map_sub, &mut grids);
    let stderr = std::fs::read_to_string(&stderr_file).unwrap();
    assert!(status.success(), "{stderr}");
    let lines: Vec<serde_json::Value> = lines
        .join()
        .unwrap()
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let frames: Vec<&serde_json::Value> = lines.iter().filter(|l| l["event"] == "frame").collect();
    assert_eq!(frames.len(), 4, "{stderr}");
    // every processed frame has its pose (TF at its stamp) and is fused, seen through the
    // camera /tf_static places (through --camera's, under 100 cells)
    let fused: Vec<&serde_json::Value> = frames
        .iter()
        .map(|f| &f["terrain_map"])
        .filter(|t| t["cells_fused"].as_u64().is_some_and(|n| n > 300))
        .collect();
    eprintln!("{} frames sent; fused: {fused:?}", k);
    assert!(fused.len() >= 3, "{frames:?}\n{stderr}");
    // the pose the node used is the drive's at the frame's stamp
    for f in &frames {
        let t = &f["terrain_map"];
        if let Some(p) = t["pose"].as_array() {
            let sec = f["stamp"]["sec"].as_i64().unwrap() - 100;
            let want = circle(3.0, 24.0, sec as f64);
            assert!((p[0].as_f64().unwrap() - want.x).abs() < 1e-9, "{t}");
            assert!((p[1].as_f64().unwrap() - want.y).abs() < 1e-9, "{t}");
        }
    }
    // each grid received is in odom and holds what the node said it had fused by then (the
    // last one may be lost as the node exits); OOD outliers are unknown in the grid
    assert!(!grids.is_empty(), "no terrain map received; {stderr}");
    let known_cells: Vec<u64> = frames
        .iter()
        .filter_map(|f| f["terrain_map"]["known_cells"].as_u64())
        .collect();
    let reported: Vec<u64> = frames
        .iter()
        .filter_map(|f| f["terrain_map"]["labelled_cells"].as_u64())
        .collect();
    for g in &grids {
        assert_eq!(g.header.frame_id, "odom");
        assert_eq!(
            (g.info.width, g.info.height, g.info.resolution),
            (240, 240, 0.1)
        );
        let known = g.data.iter().filter(|&&v| v >= 0).count() as u64;
        assert!(
            known_cells.contains(&known),
            "{known} cells known in the grid of stamp {:?}; the node said {known_cells:?}",
            g.header.stamp
        );
    }
    // the map grows as the robot drives: it remembers
    assert!(reported.windows(2).all(|w| w[1] > w[0]), "{reported:?}");
}
