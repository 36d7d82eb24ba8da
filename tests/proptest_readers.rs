//! Property tests: mutated and truncated real files — the torch.save checkpoint of the test
//! data (its pickle mutated and re-zipped, and the archive's raw bytes), the safetensors
//! goldens, and a saved cost map — given to the readers must give `Ok` or `Err`, never a
//! panic, within a memory cap. The cap is enforced by this binary's global allocator: an
//! allocation that would take the live heap past [`HEAP_CAP`] fails (and aborts the test
//! binary, which fails the run), and the peak is asserted after each property.

#[path = "hostile_support/mod.rs"]
mod support;

use proptest::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use support::*;

/// Live heap this test binary may hold, all tests together (each reader gets inputs of a
/// few hundred KiB; the readers' own budgets are far below this).
const HEAP_CAP: usize = 768 << 20;

struct Capped;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let now = LIVE.fetch_add(l.size(), Ordering::SeqCst) + l.size();
        if now > HEAP_CAP {
            LIVE.fetch_sub(l.size(), Ordering::SeqCst);
            return std::ptr::null_mut();
        }
        PEAK.fetch_max(now, Ordering::SeqCst);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size(), Ordering::SeqCst);
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Capped = Capped;

fn assert_peak() {
    let peak = PEAK.load(Ordering::SeqCst);
    assert!(peak <= HEAP_CAP, "peak heap {peak} over {HEAP_CAP}");
}

/// One edit of a byte string.
#[derive(Clone, Debug)]
enum Edit {
    /// Set the byte at (index mod len).
    Byte(prop::sample::Index, u8),
    /// Overwrite 8 bytes with an extreme little-endian integer.
    Word(prop::sample::Index, u64),
    /// Cut the input at (index mod len).
    Truncate(prop::sample::Index),
    /// Repeat a slice of up to 64 bytes in place.
    Repeat(prop::sample::Index, u8, u8),
    /// Delete up to 64 bytes.
    Delete(prop::sample::Index, u8),
}

fn edit() -> impl Strategy<Value = Edit> {
    let extreme = prop_oneof![
        Just(0u64),
        Just(u64::MAX),
        Just(1 << 63),
        Just((1 << 62) - 1),
        Just(1 << 40),
        Just(u32::MAX as u64),
        any::<u64>(),
    ];
    prop_oneof![
        (any::<prop::sample::Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Byte(i, b)),
        (any::<prop::sample::Index>(), extreme).prop_map(|(i, w)| Edit::Word(i, w)),
        any::<prop::sample::Index>().prop_map(Edit::Truncate),
        (any::<prop::sample::Index>(), 1u8..64, 1u8..16)
            .prop_map(|(i, n, k)| Edit::Repeat(i, n, k)),
        (any::<prop::sample::Index>(), 1u8..64).prop_map(|(i, n)| Edit::Delete(i, n)),
    ]
}

fn apply(mut v: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        if v.is_empty() {
            break;
        }
        match e {
            Edit::Byte(i, b) => {
                let i = i.index(v.len());
                v[i] = *b;
            }
            Edit::Word(i, w) => {
                let i = i.index(v.len());
                for (k, b) in w.to_le_bytes().iter().enumerate() {
                    if let Some(x) = v.get_mut(i + k) {
                        *x = *b;
                    }
                }
            }
            Edit::Truncate(i) => {
                let i = i.index(v.len());
                v.truncate(i);
            }
            Edit::Repeat(i, n, k) => {
                let i = i.index(v.len());
                let end = (i + *n as usize).min(v.len());
                let piece = v[i..end].to_vec();
                for _ in 0..*k {
                    v.splice(i..i, piece.iter().copied());
                }
            }
            Edit::Delete(i, n) => {
                let i = i.index(v.len());
                let end = (i + *n as usize).min(v.len());
                v.drain(i..end);
            }
        }
    }
    v
}

/// The checkpoint's entries, with `data.pkl` replaced by `pkl`, re-zipped (so the zip layer
/// is valid and the mutation reaches the pickle and tensor readers).
fn rezip(entries: &[(String, Vec<u8>)], pkl: &[u8]) -> Vec<u8> {
    let e: Vec<Entry> = entries
        .iter()
        .map(|(n, d)| {
            if n.ends_with("data.pkl") {
                Entry::stored(n, pkl)
            } else {
                Entry::stored(n, d)
            }
        })
        .collect();
    zip(&e)
}

/// The checkpoint's raw bytes, its entries, and its pickle.
type Checkpoint = (Vec<u8>, Vec<(String, Vec<u8>)>, Vec<u8>);

fn checkpoint() -> &'static Checkpoint {
    static C: std::sync::OnceLock<Checkpoint> = std::sync::OnceLock::new();
    C.get_or_init(|| {
        let raw = tiny_checkpoint();
        let entries = unzip(&raw);
        let pkl = entries
            .iter()
            .find(|(n, _)| n.ends_with("data.pkl"))
            .unwrap()
            .1
            .clone();
        (raw, entries, pkl)
    })
}

#[test]
fn the_unmutated_files_read() {
    let (raw, entries, pkl) = checkpoint();
    assert!(rsnet::weights::pickle::parse(pkl).is_ok());
    let (map, _) = rsnet::weights::pth::read(raw).unwrap();
    assert!(map.len() > 10);
    // Re-zipping changes nothing the reader sees.
    let (map2, _) = rsnet::weights::pth::read(&rezip(entries, pkl)).unwrap();
    assert_eq!(map.len(), map2.len());
    let st = std::fs::read(data("golden_tiny_pth.safetensors")).unwrap();
    assert!(rsnet::weights::safetensors::read(&st).is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_pickles_parse_or_fail(edits in prop::collection::vec(edit(), 1..6)) {
        let (_, _, pkl) = checkpoint();
        let m = apply(pkl.clone(), &edits);
        let _ = rsnet::weights::pickle::parse(&m);
        assert_peak();
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_checkpoints_read_or_fail(edits in prop::collection::vec(edit(), 1..6), raw_bytes in any::<bool>()) {
        let (raw, entries, pkl) = checkpoint();
        let m = if raw_bytes {
            apply(raw.clone(), &edits)
        } else {
            rezip(entries, &apply(pkl.clone(), &edits))
        };
        if let Ok((map, _)) = rsnet::weights::pth::read(&m) {
            // What reads is checked against the network's contract without panicking.
            let _ = rsnet::model::Params::from_tensors(&map, std::path::Path::new("mutated.pth"));
        }
        assert_peak();
    }

    #[test]
    fn mutated_safetensors_read_or_fail(edits in prop::collection::vec(edit(), 1..6), which in 0usize..2) {
        let name = ["golden_tiny_pth.safetensors", "golden_64.safetensors"][which];
        static FILES: std::sync::OnceLock<Vec<Vec<u8>>> = std::sync::OnceLock::new();
        let files = FILES.get_or_init(|| {
            ["golden_tiny_pth.safetensors", "golden_64.safetensors"]
                .iter()
                .map(|n| std::fs::read(data(n)).unwrap())
                .collect()
        });
        let orig = &files[which];
        // Most edits land in the header, where the structure is.
        let header_len = (u64::from_le_bytes(orig[..8].try_into().unwrap()) as usize + 8).min(orig.len());
        let (head, tail) = orig.split_at(header_len);
        let mut m = apply(head.to_vec(), &edits);
        m.extend_from_slice(tail);
        match rsnet::weights::safetensors::read(&m) {
            Ok((map, _)) => {
                let _ = rsnet::model::Params::from_tensors(&map, std::path::Path::new(name));
            }
            Err(e) => prop_assert!(!e.is_empty(), "{name}: empty message"),
        }
        assert_peak();
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_cost_maps_load_or_fail(yaml_edits in prop::collection::vec(edit(), 0..4), png_edits in prop::collection::vec(edit(), 0..3)) {
        let d = tempfile::tempdir().unwrap();
        let mut m = rsnet::planner::CostMap::new(40, 30, 0.05, [-1.0, 2.0]).unwrap();
        m.fill_rect(-0.5, 2.2, 0.3, 2.9, 200);
        let yaml = d.path().join("m.yaml");
        m.save(&yaml).unwrap();
        let y = apply(std::fs::read(&yaml).unwrap(), &yaml_edits);
        std::fs::write(&yaml, y).unwrap();
        let png = d.path().join("m.png");
        let p = apply(std::fs::read(&png).unwrap(), &png_edits);
        std::fs::write(&png, p).unwrap();
        if let Ok(loaded) = rsnet::planner::CostMap::load(&yaml) {
            // Whatever loads is a valid map: its extent is finite.
            prop_assert!(loaded.extent().iter().all(|v| v.is_finite()));
        }
        assert_peak();
    }
}

/// The camera file of the perception tests: ROS camera_info keys plus a pose.
const CAMERA_YAML: &str = "image_width: 128
image_height: 64
camera_matrix:
  rows: 3
  cols: 3
  data: [100, 0, 64, 0, 100, 32, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [-0.05, 0.01, 0, 0, 0]}
pose:
  translation: [0.0, 0.0, 1.0]
  rpy_deg: [0, 30, 0]
";

/// 50 points of a small scene, as PCD (ASCII or binary) or PLY (ASCII or binary
/// little-endian): the four kinds of cloud file the perception reader takes.
fn cloud_file(kind: usize) -> (&'static str, Vec<u8>) {
    let pts: Vec<[f32; 3]> = (0..50)
        .map(|i| {
            [
                i as f32 * 0.1,
                (i % 7) as f32 * 0.2 - 0.6,
                (i % 3) as f32 * 0.05,
            ]
        })
        .collect();
    let n = pts.len();
    let bin: Vec<u8> = pts
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    let text: String = pts
        .iter()
        .map(|p| format!("{} {} {}\n", p[0], p[1], p[2]))
        .collect();
    let pcd_head = |data: &str| {
        format!(
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n\
             TYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
        )
    };
    let ply_head = |format: &str| {
        format!(
            "ply\nformat {format} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n\
             property float z\nend_header\n"
        )
    };
    match kind {
        0 => (
            "pcd",
            [pcd_head("ascii").into_bytes(), text.into_bytes()].concat(),
        ),
        1 => ("pcd", [pcd_head("binary").into_bytes(), bin].concat()),
        2 => (
            "ply",
            [ply_head("ascii").into_bytes(), text.into_bytes()].concat(),
        ),
        _ => (
            "ply",
            [ply_head("binary_little_endian").into_bytes(), bin].concat(),
        ),
    }
}

#[test]
fn the_unmutated_perception_files_read() {
    let d = tempfile::tempdir().unwrap();
    for kind in 0..4 {
        let (ext, bytes) = cloud_file(kind);
        let p = d.path().join(format!("c{kind}.{ext}"));
        std::fs::write(&p, bytes).unwrap();
        let pts = rsnet::perception::points::load(&p).unwrap();
        assert_eq!(pts.len(), 50, "{}", p.display());
        assert!((pts[49][0] - 4.9).abs() < 1e-6);
    }
    // A missing cloud is reported as a missing file (the crates open it themselves).
    match rsnet::perception::points::load(&d.path().join("missing.pcd")) {
        Err(rsnet::Error::File {
            source: Some(source),
            ..
        }) => assert_eq!(source.kind(), std::io::ErrorKind::NotFound),
        other => panic!("missing.pcd: {other:?}"),
    }
    let cam = d.path().join("cam.yaml");
    std::fs::write(&cam, CAMERA_YAML).unwrap();
    rsnet::perception::camera::Camera::load(&cam).unwrap();
}

/// Headers that claim far more than the file holds: an error (or what the file really has),
/// within the memory cap, never an allocation of what the header says.
#[test]
fn cloud_headers_that_claim_millions_of_points_fail_cheaply() {
    let d = tempfile::tempdir().unwrap();
    for (kind, from, to) in [
        (1usize, "POINTS 50", "POINTS 19999999"),
        (1, "WIDTH 50", "WIDTH 19999999"),
        (3, "element vertex 50", "element vertex 4000000000"),
        (2, "element vertex 50", "element vertex 19999999"),
    ] {
        let (ext, bytes) = cloud_file(kind);
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let head_end = text
            .find(if ext == "pcd" { "DATA" } else { "end_header" })
            .unwrap();
        let mut b = bytes[..head_end].to_vec();
        let head = String::from_utf8(b.clone()).unwrap().replace(from, to);
        b = head.into_bytes();
        b.extend_from_slice(&bytes[head_end..]);
        let p = d.path().join(format!("big{kind}.{ext}"));
        std::fs::write(&p, &b).unwrap();
        let r = rsnet::perception::points::load(&p);
        if let Ok(pts) = &r {
            assert!(pts.len() <= 50, "{from} → {to}: {} points", pts.len());
        }
        assert_peak();
    }
}

#[test]
fn camera_files_that_are_huge_or_deep_are_refused_by_name() {
    let d = tempfile::tempdir().unwrap();
    let big = d.path().join("big.yaml");
    let mut text = CAMERA_YAML.to_string();
    text.push_str(&format!("# {}\n", "x".repeat(2 << 20)));
    std::fs::write(&big, text).unwrap();
    let e = rsnet::perception::camera::Camera::load(&big)
        .unwrap_err()
        .to_string();
    assert!(e.contains("big.yaml") && e.contains("camera file"), "{e}");
    let deep = d.path().join("deep.yaml");
    std::fs::write(&deep, format!("{CAMERA_YAML}extra: {}\n", "[".repeat(5000))).unwrap();
    let e = rsnet::perception::camera::Camera::load(&deep)
        .unwrap_err()
        .to_string();
    assert!(e.contains("deep.yaml") && e.contains("levels deep"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_point_clouds_read_or_fail(edits in prop::collection::vec(edit(), 1..5), kind in 0usize..4) {
        let d = tempfile::tempdir().unwrap();
        let (ext, bytes) = cloud_file(kind);
        let p = d.path().join(format!("m.{ext}"));
        std::fs::write(&p, apply(bytes, &edits)).unwrap();
        match rsnet::perception::points::load(&p) {
            // Whatever reads holds only finite points.
            Ok(pts) => prop_assert!(pts.iter().all(|q| q.iter().all(|v| v.is_finite()))),
            Err(e) => prop_assert!(e.to_string().contains("m."), "{e}"),
        }
        assert_peak();
    }

    #[test]
    fn mutated_camera_files_load_or_fail(edits in prop::collection::vec(edit(), 1..5)) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("cam.yaml");
        std::fs::write(&p, apply(CAMERA_YAML.as_bytes().to_vec(), &edits)).unwrap();
        if let Ok(cam) = rsnet::perception::camera::Camera::load(&p) {
            // A camera that loads projects a point ahead of it to finite pixels or to none.
            if let Some((u, v)) = cam.project([3.0, 0.0, 0.0]) {
                prop_assert!(u.is_finite() && v.is_finite());
            }
        }
        assert_peak();
    }
}

/// An MCAP bag of three result frames as `rsnet map --write-bag` writes them (OccupancyGrid,
/// rgb8 Image, String per frame), and one Image message's CDR bytes.
fn result_bag() -> &'static (Vec<u8>, Vec<u8>) {
    use rsnet::ros::image_msg::{Header, Stamp};
    static B: std::sync::OnceLock<(Vec<u8>, Vec<u8>)> = std::sync::OnceLock::new();
    B.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("r.mcap");
        let mut map = rsnet::planner::CostMap::new(12, 8, 0.1, [0.0, -0.4]).unwrap();
        map.fill_rect(0.2, -0.2, 0.5, 0.1, 200);
        let rgb: Vec<u8> = (0..6 * 4 * 3).map(|i| (i * 7) as u8).collect();
        let mut w = rsnet::ros::write::BagWriter::create(&path).unwrap();
        let mut image = Vec::new();
        for f in 0..3u32 {
            let h = Header {
                stamp: Stamp {
                    sec: 100 + f as i32,
                    nanosec: 5,
                },
                frame_id: "camera".into(),
            };
            w.write_frame(&h, 1_000 + f as u64, &map, (6, 4, &rgb), "{\"frame\":1}")
                .unwrap();
            image = rsnet::ros::write::encode_rgb8_image(&h, 6, 4, &rgb);
        }
        w.finish().unwrap();
        (std::fs::read(&path).unwrap(), image)
    })
}

/// Every message of every topic of `path`, decoded as an image where it is one.
fn read_whole_bag(path: &std::path::Path) -> rsnet::Result<usize> {
    let bag = rsnet::ros::bag::Bag::open(path)?;
    let mut n = 0;
    for t in bag.topics()? {
        bag.read(&t.name, Default::default(), |ev| {
            if let rsnet::ros::bag::BagEvent::Message(m) = ev {
                n += 1;
                let _ = rsnet::ros::image_msg::decode_image(&m.data);
            }
            true
        })?;
    }
    Ok(n)
}

#[test]
fn the_unmutated_bag_reads() {
    let (bag, image) = result_bag();
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("r.mcap");
    std::fs::write(&p, bag).unwrap();
    assert_eq!(read_whole_bag(&p).unwrap(), 9);
    let f = rsnet::ros::image_msg::decode_image(image).unwrap();
    assert_eq!((f.image.width, f.image.height), (6, 4));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_bags_read_or_fail(edits in prop::collection::vec(edit(), 1..5)) {
        let (bag, _) = result_bag();
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.mcap");
        std::fs::write(&p, apply(bag.clone(), &edits)).unwrap();
        if let Err(e) = read_whole_bag(&p) {
            prop_assert!(e.to_string().contains("m.mcap"), "{e}");
        }
        assert_peak();
    }

    #[test]
    fn mutated_image_messages_decode_or_fail(edits in prop::collection::vec(edit(), 1..5)) {
        let (_, image) = result_bag();
        let m = apply(image.clone(), &edits);
        if let Ok(f) = rsnet::ros::image_msg::decode_image(&m) {
            // What decodes is consistent: one RGB triple per pixel.
            prop_assert_eq!(f.image.data.len(), f.image.width * f.image.height * 3);
        }
        let _ = rsnet::ros::image_msg::decode_compressed(&m);
        let _ = rsnet::ros::image_msg::decode_camera_info(&m);
        assert_peak();
    }
}
