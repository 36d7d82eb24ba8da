//! `rsnet map --bag … --write-bag`: one folder per frame equal to `rsnet map` on the same
//! picture (same segmenter flags on both sides), camera_info intrinsics used, and the written MCAP read back: ros2 profile, the
//! three topics with their ros2msg schemas, OccupancyGrid / Image / String messages stamped
//! like the input and holding the folder's results.

mod common;

use common::bags::write_mcap;
use common::{patch, rsnet};
use rsnet::planner::map_image::cost_to_occupancy;
use rsnet::planner::CostMap;
use rsnet::ros::cdr::{CdrReader, CdrWriter};
use rsnet::ros::image_msg::decode_image;
use std::path::Path;

fn ok(o: std::process::Output) -> Vec<serde_json::Value> {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Grass on the left, sand on the right, 128 × 64.
fn scene() -> image::RgbImage {
    let a = image::open(patch("grass")).unwrap().to_rgb8();
    let b = image::open(patch("sand")).unwrap().to_rgb8();
    let mut img = image::RgbImage::new(128, 64);
    image::imageops::replace(&mut img, &a, 0, 0);
    image::imageops::replace(&mut img, &b, 64, 0);
    img
}

fn header(c: &mut CdrWriter, sec: i32, nanosec: u32) {
    common::bags::header(c, sec, nanosec, "camera_optical");
}

fn image_msg(sec: i32, nanosec: u32, img: &image::RgbImage) -> Vec<u8> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    common::bags::image_msg(
        (sec, nanosec),
        "camera_optical",
        (w, h),
        "rgb8",
        w * 3,
        img.as_raw(),
    )
}

fn camera_info_msg(w: u32, h: u32, k: [f64; 4]) -> Vec<u8> {
    let mut c = CdrWriter::new();
    header(&mut c, 10, 0);
    c.u32(h);
    c.u32(w);
    c.string("plumb_bob");
    c.u32(5);
    for _ in 0..5 {
        c.f64(0.0);
    }
    let [fx, fy, cx, cy] = k;
    for v in [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0] {
        c.f64(v);
    }
    for _ in 0..(9 + 12) {
        c.f64(0.0);
    }
    for _ in 0..6 {
        c.u32(0);
    }
    c.u8(0);
    c.finish()
}

fn write_bag(path: &Path, msgs: &[(&str, &str, u64, Vec<u8>)]) {
    write_mcap(path, msgs, None, false);
}

#[test]
fn map_bag_writes_folders_and_a_bag_foxglove_reads() {
    let dir = tempfile::tempdir().unwrap();
    let img = scene();
    let png = dir.path().join("scene.png");
    img.save(&png).unwrap();
    let bag = dir.path().join("in.mcap");
    let t0 = 1_700_000_000_000_000_000u64;
    write_bag(
        &bag,
        &[
            (
                "/cam/image_raw",
                "sensor_msgs/msg/Image",
                t0,
                image_msg(10, 5, &img),
            ),
            (
                "/cam/image_raw",
                "sensor_msgs/msg/Image",
                t0 + 100_000_000,
                image_msg(11, 0, &img),
            ),
        ],
    );
    let out = dir.path().join("out");
    let res = dir.path().join("res.mcap");
    let lines = ok(rsnet(&[
        "map",
        "--backend",
        "cpu",
        "--segmenter",
        "grid",
        "--cell",
        "64",
        "--bag",
        bag.to_str().unwrap(),
        "--topic",
        "/cam/image_raw",
        "-o",
        out.to_str().unwrap(),
        "--write-bag",
        res.to_str().unwrap(),
    ]));
    assert_eq!(lines.len(), 2);
    let reference = dir.path().join("ref");
    ok(rsnet(&[
        "map",
        "--backend",
        "cpu",
        "--segmenter",
        "grid",
        "--cell",
        "64",
        "-o",
        reference.to_str().unwrap(),
        png.to_str().unwrap(),
    ]));
    let want_cost = CostMap::load(reference.join("costmap.yaml")).unwrap();
    let want_ids = std::fs::read(reference.join("label_ids.png")).unwrap();
    for (line, name, stamp) in [
        (&lines[0], "10.000000005", (10, 5)),
        (&lines[1], "11.000000000", (11, 0)),
    ] {
        assert_eq!(line["stamp"]["sec"], stamp.0);
        assert_eq!(line["stamp"]["nanosec"], stamp.1);
        assert_eq!(line["frame_id"], "camera_optical");
        let d = out.join(name);
        assert_eq!(
            CostMap::load(d.join("costmap.yaml")).unwrap(),
            want_cost,
            "{name}"
        );
        let got_ids = image::open(d.join("label_ids.png")).unwrap().into_luma8();
        assert_eq!(
            got_ids,
            image::load_from_memory(&want_ids).unwrap().into_luma8()
        );
    }

    // The written bag, read with the mcap crate alone.
    let bytes = std::fs::read(&res).unwrap();
    let mut records = mcap::read::LinearReader::new(&bytes).unwrap();
    match records.next().unwrap().unwrap() {
        mcap::records::Record::Header(h) => assert_eq!(h.profile, "ros2"),
        other => panic!("first record {other:?}"),
    }
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut topics: Vec<(String, String)> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().unwrap();
            assert_eq!(
                (s.encoding.as_str(), c.message_encoding.as_str()),
                ("ros2msg", "cdr")
            );
            let text = std::str::from_utf8(&s.data).unwrap();
            let needed: &[&str] = match s.name.as_str() {
                "nav_msgs/msg/OccupancyGrid" => &[
                    "MapMetaData info\nint8[] data",
                    "MSG: nav_msgs/MapMetaData",
                    "MSG: geometry_msgs/Pose",
                    "MSG: geometry_msgs/Quaternion",
                    "MSG: std_msgs/Header",
                    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec",
                ],
                "sensor_msgs/msg/Image" => &[
                    "string encoding",
                    "uint32 step\nuint8[] data",
                    "MSG: std_msgs/Header",
                ],
                "std_msgs/msg/String" => &["string data"],
                other => panic!("unexpected schema {other}"),
            };
            for n in needed {
                assert!(text.contains(n), "{}: {n:?} missing", s.name);
            }
            (c.topic.clone(), s.name.clone())
        })
        .collect();
    topics.sort();
    assert_eq!(
        topics,
        vec![
            (
                "/rsnet/costmap".to_string(),
                "nav_msgs/msg/OccupancyGrid".to_string()
            ),
            (
                "/rsnet/labels".to_string(),
                "sensor_msgs/msg/Image".to_string()
            ),
            (
                "/rsnet/segments".to_string(),
                "std_msgs/msg/String".to_string()
            ),
        ]
    );
    assert_eq!(summary.stats.as_ref().unwrap().message_count, 6);
    let mut grids = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let first = m.log_time == t0;
        let name = if first {
            "10.000000005"
        } else {
            "11.000000000"
        };
        match m.channel.topic.as_str() {
            "/rsnet/costmap" => {
                grids += 1;
                let mut r = CdrReader::new(&m.data).unwrap();
                assert_eq!(r.i32("sec").unwrap(), if first { 10 } else { 11 });
                assert_eq!(r.u32("nanosec").unwrap(), if first { 5 } else { 0 });
                assert_eq!(r.string("frame_id").unwrap(), "camera_optical");
                r.i32("load sec").unwrap();
                r.u32("load ns").unwrap();
                assert_eq!(r.f32("resolution").unwrap(), want_cost.resolution());
                assert_eq!(r.u32("width").unwrap() as usize, want_cost.width());
                assert_eq!(r.u32("height").unwrap() as usize, want_cost.height());
                let pose: Vec<f64> = (0..7).map(|_| r.f64("pose").unwrap()).collect();
                let [ox, oy] = want_cost.origin();
                assert_eq!(pose, vec![ox as f64, oy as f64, 0.0, 0.0, 0.0, 0.0, 1.0]);
                let cells = r.bytes("data").unwrap();
                let want: Vec<u8> = want_cost
                    .data()
                    .iter()
                    .map(|&c| cost_to_occupancy(c) as u8)
                    .collect();
                assert_eq!(cells, &want[..]);
            }
            "/rsnet/labels" => {
                let f = decode_image(&m.data).unwrap();
                let png = image::open(out.join(name).join("labels_overlay.png"))
                    .unwrap()
                    .into_rgb8();
                assert_eq!((f.image.width, f.image.height), (128, 64));
                assert_eq!(f.image.data, png.into_raw());
            }
            "/rsnet/segments" => {
                // std_msgs/String: one string (read as bytes: a summary may be longer than
                // the reader's cap for header strings).
                let mut r = CdrReader::new(&m.data).unwrap();
                let text = r.bytes("data").unwrap().strip_suffix(&[0]).unwrap();
                let v: serde_json::Value = serde_json::from_slice(text).unwrap();
                assert_eq!(v["stamp"]["sec"], if first { 10 } else { 11 });
                assert_eq!(v["classified"], 2);
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!(grids, 2);
}

#[test]
fn camera_info_intrinsics_and_the_pgm_format() {
    let dir = tempfile::tempdir().unwrap();
    let img = scene();
    let png = dir.path().join("scene.png");
    img.save(&png).unwrap();
    let bag = dir.path().join("in.db3");
    // A sqlite3 bag: the image and its camera_info.
    {
        let c = rusqlite::Connection::open(&bag).unwrap();
        c.execute_batch(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT, type TEXT, serialization_format TEXT, offered_qos_profiles TEXT);
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp INTEGER, data BLOB);
             INSERT INTO topics VALUES (1, '/cam/image_raw', 'sensor_msgs/msg/Image', 'cdr', ''),
                                       (2, '/cam/camera_info', 'sensor_msgs/msg/CameraInfo', 'cdr', '');",
        )
        .unwrap();
        c.execute(
            "INSERT INTO messages(topic_id, timestamp, data) VALUES (2, 5, ?1)",
            [camera_info_msg(128, 64, [90.0, 95.0, 64.0, 20.0])],
        )
        .unwrap();
        c.execute(
            "INSERT INTO messages(topic_id, timestamp, data) VALUES (1, 10, ?1)",
            [image_msg(3, 0, &img)],
        )
        .unwrap();
    }
    let out = dir.path().join("out");
    ok(rsnet(&[
        "map",
        "--backend",
        "cpu",
        "--segmenter",
        "grid",
        "--cell",
        "64",
        "--bag",
        bag.to_str().unwrap(),
        "--topic",
        "/cam/image_raw",
        "--camera-info-topic",
        "/cam/camera_info",
        "--camera",
        "1,1,1,1,0.8,25",
        "--map-format",
        "pgm",
        "-o",
        out.to_str().unwrap(),
    ]));
    let reference = dir.path().join("ref");
    ok(rsnet(&[
        "map",
        "--backend",
        "cpu",
        "--segmenter",
        "grid",
        "--cell",
        "64",
        "--camera",
        "90,95,64,20,0.8,25",
        "--map-format",
        "pgm",
        "-o",
        reference.to_str().unwrap(),
        png.to_str().unwrap(),
    ]));
    let d = out.join("3.000000000");
    let yaml = std::fs::read_to_string(d.join("costmap.yaml")).unwrap();
    assert!(
        yaml.contains("image: costmap.pgm") && yaml.contains("mode: raw"),
        "{yaml}"
    );
    assert_eq!(
        std::fs::read(d.join("costmap.pgm")).unwrap(),
        std::fs::read(reference.join("costmap.pgm")).unwrap()
    );
    // one map per folder: the PGM costmap.yaml names, no lossless PNG beside it
    for dir in [&d, &reference] {
        assert!(!dir.join("costmap.png").exists(), "{}", dir.display());
    }
    let m = CostMap::load(d.join("costmap.yaml")).unwrap();
    assert!(m.data().contains(&255) && m.data().iter().any(|&c| c < 254));
    // A camera_info topic that is not one is a clear error.
    let o = rsnet(&[
        "map",
        "--backend",
        "cpu",
        "--bag",
        bag.to_str().unwrap(),
        "--topic",
        "/cam/image_raw",
        "--camera-info-topic",
        "/cam/image_raw",
        "--camera",
        "1,1,1,1,0.8,25",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("not sensor_msgs/msg/CameraInfo"), "{e}");
    // One mask cannot belong to every frame of a bag.
    let o = rsnet(&[
        "map",
        "--bag",
        bag.to_str().unwrap(),
        "--topic",
        "/cam/image_raw",
        "--segments",
        png.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("rsnet: error:") && e.contains("--segments") && e.contains("--bag"),
        "{e}"
    );
}
