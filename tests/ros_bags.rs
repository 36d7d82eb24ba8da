//! ROS 2 bags in: MCAP and sqlite3 bags built here with the `mcap` crate and rusqlite; every
//! raw encoding (with row padding), compressed PNG/JPEG, several topics, `--every`/`--start`/
//! `--end`, bad messages reported by index and skipped, a corrupt MCAP chunk skipped, hostile
//! sizes refused; `rsnet infer --bag` prints what `rsnet infer` prints for the same frames.

mod common;

use common::bags::{header, write_mcap};
use common::rsnet;
use rsnet::preprocess::Rgb8;
use rsnet::ros::bag::Bag;
use rsnet::ros::cdr::CdrWriter;
use rsnet::ros::image_msg::{decode_image, Stamp};
use rsnet::ros::{run_frames, FrameEvent, FrameOptions, FrameSource};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const IMAGE: &str = "sensor_msgs/msg/Image";
const COMPRESSED: &str = "sensor_msgs/msg/CompressedImage";

/// A message to put in a bag: topic, type, log time (ns), CDR bytes.
type Msg = (String, &'static str, u64, Vec<u8>);

/// `sensor_msgs/msg/Image` of `rgb` in `encoding`, each row padded to `pad` extra bytes.
fn image_msg(stamp: (i32, u32), img: &Rgb8, encoding: &str, pad: usize) -> Vec<u8> {
    let bpp = match encoding {
        "mono8" => 1,
        "rgb8" | "bgr8" => 3,
        _ => 4,
    };
    let step = img.width * bpp + pad;
    let mut data = Vec::with_capacity(step * img.height);
    for y in 0..img.height {
        for x in 0..img.width {
            let p = &img.data[(y * img.width + x) * 3..][..3];
            match encoding {
                "mono8" => data.push(p[0]),
                "rgb8" => data.extend_from_slice(p),
                "bgr8" => data.extend_from_slice(&[p[2], p[1], p[0]]),
                "rgba8" => data.extend_from_slice(&[p[0], p[1], p[2], 200]),
                "bgra8" => data.extend_from_slice(&[p[2], p[1], p[0], 200]),
                _ => data.extend_from_slice(&[p[0], p[1], p[2], 0]),
            }
        }
        data.extend(std::iter::repeat_n(0xAB, pad));
    }
    common::bags::image_msg(
        stamp,
        "camera",
        (img.width, img.height),
        encoding,
        step,
        &data,
    )
}

fn compressed_msg(stamp: (i32, u32), format: &str, bytes: &[u8]) -> Vec<u8> {
    let mut c = CdrWriter::new();
    header(&mut c, stamp.0, stamp.1, "camera");
    c.string(format);
    c.bytes(bytes);
    c.finish()
}

fn encode(img: &Rgb8, fmt: image::ImageFormat) -> Vec<u8> {
    let buf =
        image::RgbImage::from_raw(img.width as u32, img.height as u32, img.data.clone()).unwrap();
    let mut out = Vec::new();
    image::DynamicImage::ImageRgb8(buf)
        .write_to(&mut std::io::Cursor::new(&mut out), fmt)
        .unwrap();
    out
}

/// A deterministic test picture.
fn picture(w: usize, h: usize, seed: u32) -> Rgb8 {
    let mut s = seed.wrapping_mul(2654435761).wrapping_add(1);
    let data = (0..w * h * 3)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 24) as u8
        })
        .collect();
    Rgb8::new(w, h, data).unwrap()
}

fn grey_of(img: &Rgb8) -> Rgb8 {
    // mono8 carries the red channel here; decoding copies it to R, G, B.
    let data = img
        .data
        .chunks(3)
        .flat_map(|p| [p[0], p[0], p[0]])
        .collect();
    Rgb8::new(img.width, img.height, data).unwrap()
}

fn write_db3(path: &Path, msgs: &[Msg]) {
    let c = rusqlite::Connection::open(path).unwrap();
    c.execute_batch(
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, \
         serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
         CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, \
         timestamp INTEGER NOT NULL, data BLOB NOT NULL);",
    )
    .unwrap();
    let mut ids: HashMap<String, i64> = HashMap::new();
    for (topic, ty, t, data) in msgs {
        let n = ids.len() as i64 + 1;
        let id = *ids.entry(topic.clone()).or_insert_with(|| {
            c.execute(
                "INSERT INTO topics VALUES (?1, ?2, ?3, 'cdr', '')",
                (n, topic, ty),
            )
            .unwrap();
            n
        });
        c.execute(
            "INSERT INTO messages(topic_id, timestamp, data) VALUES (?1, ?2, ?3)",
            (id, *t as i64, data),
        )
        .unwrap();
    }
}

/// Every frame or problem on `topic`.
fn collect(bag: &Path, topic: &str, opts: &FrameOptions) -> Vec<FrameEvent> {
    let src = FrameSource::new(Bag::open(bag).unwrap(), topic, opts).unwrap();
    let mut all = Vec::new();
    run_frames(src, opts, |ev, _| {
        all.extend(ev);
        Ok(())
    })
    .unwrap();
    all
}

fn frames(ev: &[FrameEvent]) -> Vec<&rsnet::ros::Frame> {
    ev.iter()
        .filter_map(|e| match e {
            FrameEvent::Frame(f) => Some(f),
            _ => None,
        })
        .collect()
}

fn bad(ev: &[FrameEvent]) -> Vec<&str> {
    ev.iter()
        .filter_map(|e| match e {
            FrameEvent::Bad(m) => Some(m.as_str()),
            _ => None,
        })
        .collect()
}

const T0: u64 = 1_700_000_000_000_000_000;

#[test]
fn cdr_layout_is_ros2s() {
    // A 1×1 rgb8 Image assembled by hand from the CDR rules: fields aligned to their size
    // from the end of the 4-byte encapsulation header, strings counting their NUL.
    let mut m = vec![0, 1, 0, 0];
    m.extend_from_slice(&7i32.to_le_bytes()); // stamp.sec
    m.extend_from_slice(&9u32.to_le_bytes()); // stamp.nanosec
    m.extend_from_slice(&4u32.to_le_bytes());
    m.extend_from_slice(b"cam\0"); // frame_id
    m.extend_from_slice(&1u32.to_le_bytes()); // height
    m.extend_from_slice(&1u32.to_le_bytes()); // width
    m.extend_from_slice(&5u32.to_le_bytes());
    m.extend_from_slice(b"rgb8\0"); // encoding, ends at body byte 33
    m.push(0); // is_bigendian (33)
    m.extend_from_slice(&[0, 0]); // pad to 36
    m.extend_from_slice(&3u32.to_le_bytes()); // step
    m.extend_from_slice(&3u32.to_le_bytes());
    m.extend_from_slice(&[10, 20, 30]);
    let f = decode_image(&m).unwrap();
    assert_eq!(f.header.stamp, Stamp { sec: 7, nanosec: 9 });
    assert_eq!(f.header.frame_id, "cam");
    assert_eq!(f.image.data, vec![10, 20, 30]);
    // The test's own encoder writes the same bytes.
    let img = Rgb8::new(1, 1, vec![10, 20, 30]).unwrap();
    let mut c = CdrWriter::new();
    header(&mut c, 7, 9, "cam");
    c.u32(1);
    c.u32(1);
    c.string("rgb8");
    c.u8(0);
    c.u32(3);
    c.bytes(&img.data);
    assert_eq!(c.finish(), m);
}

/// Every encoding on its own topic, plus a topic of another type.
fn encodings_bag() -> (Vec<Msg>, HashMap<String, Rgb8>) {
    let img = picture(13, 7, 1);
    let mut msgs = Vec::new();
    let mut want = HashMap::new();
    for (i, enc) in ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"]
        .iter()
        .enumerate()
    {
        for pad in [0usize, 5] {
            let topic = format!("/cam/{enc}_pad{pad}");
            msgs.push((
                topic.clone(),
                IMAGE,
                T0 + i as u64,
                image_msg((1, i as u32), &img, enc, pad),
            ));
            want.insert(
                topic,
                if *enc == "mono8" {
                    grey_of(&img)
                } else {
                    img.clone()
                },
            );
        }
    }
    let png = encode(&img, image::ImageFormat::Png);
    msgs.push((
        "/cam/png".into(),
        COMPRESSED,
        T0 + 10,
        compressed_msg((2, 0), "png", &png),
    ));
    want.insert("/cam/png".into(), img.clone());
    let jpg = encode(&img, image::ImageFormat::Jpeg);
    let jpg_rgb = image::load_from_memory(&jpg).unwrap().into_rgb8();
    msgs.push((
        "/cam/jpeg".into(),
        COMPRESSED,
        T0 + 11,
        compressed_msg((3, 0), "rgb8; jpeg compressed bgr8", &jpg),
    ));
    want.insert(
        "/cam/jpeg".into(),
        Rgb8::new(13, 7, jpg_rgb.into_raw()).unwrap(),
    );
    let mut s = CdrWriter::new();
    s.string("hello");
    msgs.push((
        "/chatter".into(),
        "std_msgs/msg/String",
        T0 + 12,
        s.finish(),
    ));
    (msgs, want)
}

#[test]
fn every_encoding_from_mcap_and_db3() {
    let dir = tempfile::tempdir().unwrap();
    let (msgs, want) = encodings_bag();
    let mcap = dir.path().join("e.mcap");
    write_mcap(&mcap, &msgs, Some(256), true);
    let db3 = dir.path().join("e.db3");
    write_db3(&db3, &msgs);
    for bag in [&mcap, &db3] {
        let b = Bag::open(bag).unwrap();
        let topics = b.topics().unwrap();
        assert_eq!(topics.len(), want.len() + 1, "{bag:?}");
        assert!(topics.iter().all(|t| t.count == Some(1)));
        for (topic, img) in &want {
            let ev = collect(bag, topic, &FrameOptions::default());
            let f = frames(&ev);
            assert_eq!(f.len(), 1, "{bag:?} {topic}: {:?}", bad(&ev));
            assert_eq!((f[0].image.width, f[0].image.height), (13, 7));
            assert!(
                f[0].image.data == img.data,
                "{bag:?} {topic}: pixels differ"
            );
            assert_eq!(f[0].header.frame_id, "camera");
        }
        // A topic that is not an image, and one that does not exist (the error lists topics).
        let e = FrameSource::new(
            Bag::open(bag).unwrap(),
            "/chatter",
            &FrameOptions::default(),
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.contains("std_msgs/msg/String") && e.contains("not sensor_msgs"),
            "{e}"
        );
        let e = FrameSource::new(Bag::open(bag).unwrap(), "/nope", &FrameOptions::default())
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("no topic \"/nope\"")
                && e.contains("/cam/rgb8_pad5 (sensor_msgs/msg/Image)"),
            "{e}"
        );
    }
}

#[test]
fn bad_messages_are_reported_by_index_and_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let img = picture(8, 4, 2);
    let good = |i: u32| image_msg((5, i), &img, "rgb8", 2);
    let mut truncated = good(1);
    truncated.truncate(truncated.len() - 3);
    let mut big = CdrWriter::new();
    header(&mut big, 5, 4, "camera");
    big.u32(40_001); // height over the side limit
    big.u32(40_001);
    big.string("rgb8");
    big.u8(0);
    big.u32(120_003);
    big.bytes(&[0; 16]);
    let mut hostile = CdrWriter::new();
    header(&mut hostile, 5, 5, "camera");
    hostile.u32(4);
    hostile.u32(8);
    hostile.string("rgb8");
    hostile.u8(0);
    hostile.u32(24);
    hostile.u32(u32::MAX); // data claims 4 GiB
    let bodies = vec![
        good(0),
        truncated,
        image_msg((5, 2), &img, "yuv422", 0),
        vec![0, 1],
        big.finish(),
        hostile.finish(),
        good(6),
    ];
    let msgs: Vec<Msg> = bodies
        .into_iter()
        .enumerate()
        .map(|(i, b)| ("/cam".to_string(), IMAGE, T0 + i as u64 * 1000, b))
        .collect();
    let mcap = dir.path().join("b.mcap");
    write_mcap(&mcap, &msgs, None, false);
    let db3 = dir.path().join("b.db3");
    write_db3(&db3, &msgs);
    for bag in [&mcap, &db3] {
        let ev = collect(bag, "/cam", &FrameOptions::default());
        let f = frames(&ev);
        assert_eq!(
            f.iter().map(|f| f.index).collect::<Vec<_>>(),
            vec![0, 6],
            "{bag:?}"
        );
        assert!(f.iter().all(|f| f.image.data == img.data));
        let b = bad(&ev);
        assert_eq!(b.len(), 5, "{b:?}");
        let expect = [
            ("message 1 ", "truncated"),
            ("message 2 ", "unsupported encoding \"yuv422\""),
            ("message 3 ", "truncated"),
            ("message 4 ", "40001×40001"),
            ("message 5 ", "truncated"),
        ];
        for (m, (idx, what)) in b.iter().zip(expect) {
            assert!(m.contains(idx) && m.contains(what), "{m}");
        }
    }
}

#[test]
fn a_corrupt_chunk_is_skipped_and_reading_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let img = picture(16, 8, 3);
    let msgs: Vec<Msg> = (0..6)
        .map(|i| {
            (
                "/cam".to_string(),
                IMAGE,
                T0 + i * 1000,
                image_msg((6, i as u32), &img, "rgb8", 0),
            )
        })
        .collect();
    let path = dir.path().join("c.mcap");
    // Chunks of about one message each.
    write_mcap(&path, &msgs, Some(64), false);
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    // The chunk holding message 2 (log time T0 + 2000 ns).
    // Chunk 2's first record length (after the chunk header: opcode, length, start and end
    // times, uncompressed size and CRC, an empty compression string, the records length,
    // then the message's opcode) made absurd.
    let c = summary
        .chunk_indexes
        .iter()
        .find(|c| c.message_start_time == T0 + 2000)
        .unwrap();
    assert_eq!(
        (c.message_end_time, c.compression.as_str()),
        (T0 + 2000, "")
    );
    let at = (c.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + 8 + 1) as usize;
    bytes[at + 5] = 0x7F;
    std::fs::write(&path, &bytes).unwrap();
    let ev = collect(&path, "/cam", &FrameOptions::default());
    assert_eq!(
        frames(&ev).iter().map(|f| f.index).collect::<Vec<_>>(),
        vec![0, 1, 3, 4, 5]
    );
    let b = bad(&ev);
    assert_eq!(b.len(), 1, "{b:?}");
    assert!(
        b[0].contains("corrupt") && b[0].contains("messages 2..3 of the topic are lost"),
        "{}",
        b[0]
    );
}

#[test]
fn log_times_list_the_topics_messages_and_offset_a_range_read_to_whole_topic_indexes() {
    let dir = tempfile::tempdir().unwrap();
    let img = picture(4, 4, 5);
    // 9 frames on /cam, 7 ms apart, interleaved with another topic.
    let mut msgs: Vec<Msg> = Vec::new();
    let times: Vec<u64> = (0..9u64).map(|i| T0 + i * 7_000_000).collect();
    for (i, &t) in times.iter().enumerate() {
        msgs.push((
            "/cam".into(),
            IMAGE,
            t,
            image_msg((9, i as u32), &img, "rgb8", 0),
        ));
        msgs.push((
            "/other".into(),
            IMAGE,
            t + 1,
            image_msg((9, 0), &img, "rgb8", 0),
        ));
    }
    let chunked = dir.path().join("chunked.mcap");
    write_mcap(&chunked, &msgs, Some(300), true);
    let db3 = dir.path().join("t.db3");
    write_db3(&db3, &msgs);
    for bag in [&chunked, &db3] {
        let b = Bag::open(bag).unwrap();
        assert_eq!(b.log_times("/cam").unwrap(), times, "{bag:?}");
        // A read from the 4th message's time: its indexes plus the count before it are the
        // whole topic's.
        let start = times[3];
        let before = b
            .log_times("/cam")
            .unwrap()
            .iter()
            .filter(|&&t| t < start)
            .count() as u64;
        assert_eq!(before, 3);
        let mut got = Vec::new();
        b.read(
            "/cam",
            rsnet::ros::bag::TimeRange {
                start: Some(start),
                end: Some(times[6]),
            },
            |ev| {
                if let rsnet::ros::bag::BagEvent::Message(m) = ev {
                    got.push((before + m.index, m.log_time));
                }
                true
            },
        )
        .unwrap();
        assert_eq!(
            got,
            vec![(3, times[3]), (4, times[4]), (5, times[5])],
            "{bag:?}"
        );
        let err = b.log_times("/nope").unwrap_err().to_string();
        assert!(err.contains("no topic \"/nope\""), "{err}");
    }
    // A corrupt chunk's messages are still listed (its message index is intact): the indexes
    // that reading reports as lost are counted, so later messages keep their whole-topic index.
    let cam: Vec<Msg> = msgs.iter().filter(|m| m.0 == "/cam").cloned().collect();
    let path = dir.path().join("c.mcap");
    write_mcap(&path, &cam, Some(64), false);
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let c = summary
        .chunk_indexes
        .iter()
        .find(|c| c.message_start_time == times[2])
        .unwrap();
    let at = (c.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + 8 + 1) as usize;
    bytes[at + 5] = 0x7F;
    std::fs::write(&path, &bytes).unwrap();
    let b = Bag::open(&path).unwrap();
    assert_eq!(b.log_times("/cam").unwrap(), times);
    // Read from the 2nd message numbered as the whole topic: the lost chunk is named with the
    // topic's indexes, and the messages after it keep theirs.
    let (mut idx, mut skipped) = (Vec::new(), Vec::new());
    b.read_indexed(
        "/cam",
        rsnet::ros::bag::TimeRange {
            start: Some(times[1]),
            end: Some(times[5]),
        },
        1,
        |ev| {
            match ev {
                rsnet::ros::bag::BagEvent::Message(m) => idx.push(m.index),
                rsnet::ros::bag::BagEvent::Skipped(s) => skipped.push(s),
            }
            true
        },
    )
    .unwrap();
    assert_eq!(idx, vec![1, 3, 4]);
    assert_eq!(skipped.len(), 1, "{skipped:?}");
    assert!(
        skipped[0].contains("messages 2..3 of the topic are lost"),
        "{}",
        skipped[0]
    );
}

#[test]
fn every_start_and_end_select_messages() {
    let dir = tempfile::tempdir().unwrap();
    let img = picture(4, 4, 4);
    // 10 frames 0.1 s apart, interleaved with another topic.
    let mut msgs: Vec<Msg> = Vec::new();
    for i in 0..10u64 {
        msgs.push((
            "/cam".into(),
            IMAGE,
            T0 + i * 100_000_000,
            image_msg((7, i as u32), &img, "rgb8", 0),
        ));
        msgs.push((
            "/cam2".into(),
            IMAGE,
            T0 + i * 100_000_000 + 1,
            image_msg((8, i as u32), &img, "rgb8", 0),
        ));
    }
    let mcap = dir.path().join("t.mcap");
    write_mcap(&mcap, &msgs, Some(300), true);
    let db3 = dir.path().join("t.db3");
    write_db3(&db3, &msgs);
    for bag in [&mcap, &db3] {
        let nanos = |o: &FrameOptions| -> Vec<u32> {
            frames(&collect(bag, "/cam", o))
                .iter()
                .map(|f| f.header.stamp.nanosec)
                .collect()
        };
        let every = FrameOptions {
            every: 3,
            batch: 2,
            ..Default::default()
        };
        assert_eq!(nanos(&every), vec![0, 3, 6, 9], "{bag:?}");
        let window = FrameOptions {
            start_s: Some(0.25),
            end_s: Some(0.75),
            batch: 1,
            ..Default::default()
        };
        assert_eq!(nanos(&window), vec![3, 4, 5, 6, 7], "{bag:?}");
        let both = FrameOptions {
            every: 2,
            start_s: Some(0.25),
            end_s: Some(0.75),
            ..Default::default()
        };
        assert_eq!(nanos(&both), vec![3, 5, 7], "{bag:?}");
    }
}

/// Validation patches of the committed test subset.
fn patches(n: usize) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/test_subset");
    let idx = std::fs::read_to_string(root.join("index.csv")).unwrap();
    idx.lines()
        .skip(1)
        .step_by(7)
        .take(n)
        .map(|l| root.join(l.split(',').next().unwrap()))
        .collect()
}

fn json_lines(o: &std::process::Output) -> Vec<serde_json::Value> {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// `|a − b|` over two JSON number arrays (paths name them in the message), or a panic
/// saying where they part.
fn assert_close(what: &str, got: &serde_json::Value, want: &serde_json::Value) {
    let (g, w) = (got.as_array(), want.as_array());
    let (Some(g), Some(w)) = (g, w) else {
        panic!("{what}: not arrays: {got} vs {want}");
    };
    assert_eq!(g.len(), w.len(), "{what}: lengths");
    let mut worst = (0usize, 0f64);
    for (i, (a, b)) in g.iter().zip(w).enumerate() {
        let d = (a.as_f64().unwrap() - b.as_f64().unwrap()).abs();
        if d > worst.1 {
            worst = (i, d);
        }
    }
    assert!(
        worst.1 <= 1e-6,
        "{what}: entry {} differs by {:e} ({} vs {})",
        worst.0,
        worst.1,
        g[worst.0],
        w[worst.0]
    );
}

fn assert_num_close(what: &str, got: &serde_json::Value, want: &serde_json::Value) {
    assert_close(what, &serde_json::json!([got]), &serde_json::json!([want]));
}

#[test]
fn infer_bag_equals_infer_on_the_frames_as_png() {
    let dir = tempfile::tempdir().unwrap();
    let imgs: Vec<Rgb8> = patches(3)
        .iter()
        .map(|p| rsnet::preprocess::load_image(p).unwrap())
        .collect();
    let grey: Vec<Rgb8> = imgs.iter().map(grey_of).collect();
    let jpegs: Vec<Vec<u8>> = imgs
        .iter()
        .map(|i| encode(i, image::ImageFormat::Jpeg))
        .collect();
    let jpeg_px: Vec<Rgb8> = jpegs
        .iter()
        .map(|j| {
            let d = image::load_from_memory(j).unwrap().into_rgb8();
            Rgb8::new(d.width() as usize, d.height() as usize, d.into_raw()).unwrap()
        })
        .collect();
    // One topic per encoding, each carrying the three frames (odd frames with 3 bytes of row
    // padding), their stamps interleaved in log time; what each topic's frames are as pixels.
    let stamp = |i: usize| (100 + i as i32, 7 * i as u32);
    let mut msgs: Vec<Msg> = Vec::new();
    // The three sets of pixels: the frames, their grey (mono8), their JPEG decoded.
    let sets = [&imgs, &grey, &jpeg_px];
    let mut topics: Vec<(String, usize)> = Vec::new();
    let encodings = ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "png", "jpeg"];
    for (k, enc) in encodings.iter().enumerate() {
        let topic = format!("/camera/{enc}");
        let set = match *enc {
            "mono8" => 1,
            "jpeg" => 2,
            _ => 0,
        };
        for (i, img) in imgs.iter().enumerate() {
            let t = T0 + i as u64 * 50_000_000 + k as u64;
            let (ty, body) = match *enc {
                "png" => (
                    COMPRESSED,
                    compressed_msg(stamp(i), "png", &encode(img, image::ImageFormat::Png)),
                ),
                "jpeg" => (
                    COMPRESSED,
                    compressed_msg(stamp(i), "rgb8; jpeg compressed bgr8", &jpegs[i]),
                ),
                raw => (IMAGE, image_msg(stamp(i), img, raw, 3 * (i % 2))),
            };
            msgs.push((topic.clone(), ty, t, body));
        }
        topics.push((topic, set));
    }
    msgs.push((
        "/camera/other".into(),
        IMAGE,
        T0 + 1,
        image_msg((1, 1), &imgs[0], "rgb8", 0),
    ));
    msgs.sort_by_key(|m| m.2);
    let mcap = dir.path().join("i.mcap");
    write_mcap(&mcap, &msgs, Some(4096), true);
    let db3 = dir.path().join("i.db3");
    write_db3(&db3, &msgs);

    // The decoded frames are the pixels the PNGs hold (a failure here is in decoding).
    for bag in [&mcap, &db3] {
        for (topic, set) in &topics {
            let want = sets[*set];
            let opts = FrameOptions {
                batch: 2,
                ..Default::default()
            };
            let ev = collect(bag, topic, &opts);
            let f = frames(&ev);
            assert_eq!(f.len(), 3, "{bag:?} {topic}: {:?}", bad(&ev));
            for (i, (f, w)) in f.iter().zip(want.iter()).enumerate() {
                assert_eq!(f.index, i as u64);
                assert_eq!(
                    (f.header.stamp.sec, f.header.stamp.nanosec),
                    stamp(i),
                    "{bag:?} {topic}"
                );
                assert!(
                    f.image.data == w.data,
                    "{bag:?} {topic} frame {i}: pixels differ"
                );
            }
        }
    }

    // `rsnet infer` on the frames saved as PNG, once per distinct set of pixels.
    let mut png_runs: Vec<Vec<serde_json::Value>> = Vec::new();
    for (set, want) in sets.iter().enumerate() {
        let paths: Vec<String> = want
            .iter()
            .enumerate()
            .map(|(i, img)| {
                let p = dir.path().join(format!("set{set}_f{i}.png"));
                std::fs::write(&p, encode(img, image::ImageFormat::Png)).unwrap();
                p.display().to_string()
            })
            .collect();
        let mut args = vec!["infer", "--backend", "cpu"];
        args.extend(paths.iter().map(String::as_str));
        let lines = json_lines(&rsnet(&args));
        assert_eq!(lines.len(), 3);
        png_runs.push(lines);
    }
    // `rsnet infer --bag` on every topic of both bags, in batches of 2 (the PNG runs had one
    // batch of 3): the same numbers, frame by frame.
    for bag in [&mcap, &db3] {
        for (topic, set) in &topics {
            let want = &png_runs[*set];
            let got = json_lines(&rsnet(&[
                "infer",
                "--backend",
                "cpu",
                "--batch",
                "2",
                "--bag",
                bag.to_str().unwrap(),
                "--topic",
                topic,
            ]));
            assert_eq!(got.len(), 3, "{bag:?} {topic}");
            for (i, (g, w)) in got.iter().zip(want).enumerate() {
                let what = format!("{} {topic} frame {i}", bag.display());
                assert_eq!(g["topic"], topic.as_str());
                assert_eq!(g["stamp"]["sec"], stamp(i).0 as i64);
                assert_eq!(g["stamp"]["nanosec"], stamp(i).1 as i64);
                assert_eq!(g["frame_id"], "camera");
                assert_eq!(g["index"], i as i64);
                assert!(g.get("image").is_none());
                let spectrum = g["spectrum"].as_array().unwrap();
                assert!(spectrum.len() > 1000, "{what}: {} bands", spectrum.len());
                assert_close(&format!("{what}: spectrum"), &g["spectrum"], &w["spectrum"]);
                for key in ["trained", "backend"] {
                    assert_eq!(g[key], w[key], "{what}: {key}");
                }
                // The heads the weights have (the bundled default has all three).
                for key in ["terrain", "friction", "ood"] {
                    assert_eq!(g[key].is_null(), w[key].is_null(), "{what}: {key}");
                }
                if !w["terrain"].is_null() {
                    let t = |v: &serde_json::Value| v["terrain"]["probabilities"].clone();
                    let (gp, wp) = (t(g), t(w));
                    let (gp, wp) = (gp.as_object().unwrap(), wp.as_object().unwrap());
                    assert!(gp.keys().eq(wp.keys()), "{what}: classes");
                    assert_eq!(g["terrain"]["label"], w["terrain"]["label"], "{what}");
                    let vals = |m: &serde_json::Map<String, serde_json::Value>| {
                        serde_json::Value::Array(m.values().cloned().collect())
                    };
                    assert_close(&format!("{what}: probabilities"), &vals(gp), &vals(wp));
                }
                if !w["friction"].is_null() {
                    assert_num_close(&format!("{what}: friction"), &g["friction"], &w["friction"]);
                }
                if !w["ood"].is_null() {
                    let (go, wo) = (&g["ood"], &w["ood"]);
                    assert_num_close(&format!("{what}: ood"), &go["score"], &wo["score"]);
                    assert_eq!(go["outlier"], wo["outlier"], "{what}: outlier");
                }
            }
        }
    }
    // A missing topic is a clear error listing what the bag has; a bad message fails the run
    // at the end but the good frames are printed.
    let o = rsnet(&["infer", "--bag", mcap.to_str().unwrap(), "--topic", "/nope"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("rsnet: error: bag") && e.contains("/camera/rgb8 (sensor_msgs/msg/Image)"),
        "{e}"
    );
    let mut msgs2 = msgs.clone();
    msgs2.insert(
        1,
        ("/camera/rgb8".into(), IMAGE, T0 + 10, vec![0, 1, 0, 0, 1]),
    );
    let bad = dir.path().join("bad.db3");
    write_db3(&bad, &msgs2);
    let o = rsnet(&[
        "infer",
        "--backend",
        "cpu",
        "--bag",
        bad.to_str().unwrap(),
        "--topic",
        "/camera/rgb8",
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("/camera/rgb8 message 1 ") && e.contains("skipped"),
        "{e}"
    );
    assert!(e.contains("1 messages could not be used"), "{e}");
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 3);
}

#[test]
#[cfg(not(feature = "ros2"))]
fn ros2_without_the_feature_says_how_to_build_it() {
    let o = rsnet(&["ros2", "--image-topic", "/camera/image_raw"]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("rsnet: error:") && e.contains("--features ros2"),
        "{e}"
    );
}
