//! Writes a ROS 2 MCAP bag of 1280×720 frames for the `infer --bag` / `map --bag` benchmark:
//! `cargo run --release --example ros_bench_bag -- OUT.mcap FRAMES [raw|jpeg]`. Each frame
//! tiles the committed test patches (shifted per frame), on `/camera/image_raw` as rgb8
//! `sensor_msgs/msg/Image` or, with `jpeg`, on `/camera/image_raw/compressed`.

use rsnet::ros::cdr::CdrWriter;
use std::collections::BTreeMap;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (out, n, jpeg) = match args.as_slice() {
        [_, out, n] => (out.clone(), n.parse::<u32>()?, false),
        [_, out, n, kind] => (out.clone(), n.parse::<u32>()?, kind == "jpeg"),
        _ => return Err("usage: ros_bench_bag OUT.mcap FRAMES [raw|jpeg]".into()),
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/test_subset");
    let index = std::fs::read_to_string(root.join("index.csv"))?;
    let patches: Vec<image::RgbImage> = index
        .lines()
        .skip(1)
        .take(64)
        .map(|l| image::open(root.join(l.split(',').next().unwrap())).map(|i| i.to_rgb8()))
        .collect::<Result<_, _>>()?;
    let (w, h) = (1280u32, 720u32);
    let f = std::io::BufWriter::new(std::fs::File::create(&out)?);
    let mut bag = mcap::WriteOptions::new().profile("ros2").create(f)?;
    let (ty, topic) = if jpeg {
        (
            "sensor_msgs/msg/CompressedImage",
            "/camera/image_raw/compressed",
        )
    } else {
        ("sensor_msgs/msg/Image", "/camera/image_raw")
    };
    let schema = bag.add_schema(ty, "ros2msg", b"")?;
    let ch = bag.add_channel(schema, topic, "cdr", &BTreeMap::new())?;
    for i in 0..n {
        let img = image::RgbImage::from_fn(w, h, |x, y| {
            let p = &patches[((x / 64 + y / 64 * 20 + i) as usize) % patches.len()];
            *p.get_pixel(x % p.width(), y % p.height())
        });
        let mut c = CdrWriter::new();
        c.i32(1000 + i as i32 / 30);
        c.u32((i % 30) * 33_333_333);
        c.string("camera");
        if jpeg {
            let mut bytes = Vec::new();
            image::DynamicImage::ImageRgb8(img).write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Jpeg,
            )?;
            c.string("jpeg");
            c.bytes(&bytes);
        } else {
            c.u32(h);
            c.u32(w);
            c.string("rgb8");
            c.u8(0);
            c.u32(w * 3);
            c.bytes(img.as_raw());
        }
        let t = 1_700_000_000_000_000_000 + i as u64 * 33_333_333;
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: i,
            log_time: t,
            publish_time: t,
        };
        bag.write_to_known_channel(&header, &c.finish())?;
    }
    bag.finish()?;
    eprintln!("wrote {n} frames of {w}x{h} to {out} ({topic})");
    Ok(())
}
