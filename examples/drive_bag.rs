//! Writes the synthetic drive of `tests/terrain_map.rs` as a ROS 2 bag: a 640×480 camera
//! (fx = fy = 500, 1 m up, pitched 50° down) on a robot driving once round a 3 m circle over
//! ground of known class regions tiled with test-subset patches, N frames (one a second),
//! `/odom` and `/tf` at 20 Hz, `/tf_static` with the camera on `base_link`.
//!
//! `cargo run --release --example drive_bag -- OUT.mcap [N] [FIRST_FRAME.png]`

use rsnet::ros::drive_sim::{circle, write_drive_bag, DriveBag, GroundScene};

fn main() -> rsnet::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = args
        .first()
        .ok_or_else(|| rsnet::Error::Input("usage: drive_bag OUT.mcap [N] [FIRST.png]".into()))?;
    let n: usize = args
        .get(1)
        .map_or(Ok(24), |s| s.parse())
        .map_err(|e| rsnet::Error::Input(format!("N: {e}")))?;
    let labels = rsnet::weights::load_default()?
        .meta
        .labels
        .ok_or_else(|| rsnet::Error::Other("the bundled weights have no labels".into()))?;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/test_subset");
    let scene = GroundScene::of_subset(&root, &labels)?;
    let cam = rsnet::ros::drive_sim::drive_camera()?;
    let t0: i64 = 1_700_000_000_000_000_000;
    let period = n as f64;
    let bag = DriveBag {
        frame_stamps: (0..n as i64).map(|k| t0 + k * 1_000_000_000).collect(),
        odom_hz: 20.0,
        tf: true,
        poses_until: None,
    };
    write_drive_bag(std::path::Path::new(out), &scene, &cam, &bag, |t| {
        circle(3.0, period, t)
    })?;
    if let Some(png) = args.get(2) {
        let img = scene.render(&cam, circle(3.0, period, 0.0))?;
        let buf = image::RgbImage::from_raw(img.width as u32, img.height as u32, img.data)
            .expect("one pixel each");
        buf.save(png)
            .map_err(|e| rsnet::Error::Other(format!("{png}: {e}")))?;
    }
    eprintln!("{out}: {n} frames round a 3 m circle, /odom and /tf at 20 Hz");
    Ok(())
}
