//! Cost-map files: PNG + YAML round trip, map_server modes, label maps, bad files.

use rsnet::planner::costmap::{LETHAL, UNKNOWN};
use rsnet::planner::{CostMap, TerrainCostTable};
use rsnet::Error;
use std::path::Path;

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn png(dir: &Path, name: &str, w: u32, h: u32, f: impl Fn(u32, u32) -> u8) {
    let img = image::GrayImage::from_fn(w, h, |x, y| image::Luma([f(x, y)]));
    img.save(dir.join(name)).unwrap();
}

fn err_of(r: rsnet::Result<CostMap>) -> String {
    match r {
        Err(Error::Planner(m)) => m,
        Err(e) => panic!("expected a planner error, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn save_load_round_trip_keeps_cells_and_orientation() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = CostMap::new(7, 5, 0.25, [-1.0, 2.5]).unwrap();
    for (i, d) in m.data_mut().iter_mut().enumerate() {
        *d = (i * 7 % 256) as u8;
    }
    m.set(0, 0, 254);
    m.set(6, 4, 255);
    m.save(dir.path().join("m.yaml")).unwrap();
    assert!(dir.path().join("m.png").exists());
    let back = CostMap::load(dir.path().join("m.yaml")).unwrap();
    assert_eq!(back, m);
    // map_server orientation: the image's bottom-left pixel is cell (0, 0).
    let img = image::open(dir.path().join("m.png")).unwrap().into_luma8();
    assert_eq!(img.get_pixel(0, 4).0[0], 254);
    assert_eq!(img.get_pixel(6, 0).0[0], 255);
}

#[test]
fn trinary_scale_and_labels_modes() {
    let dir = tempfile::tempdir().unwrap();
    // Column 0 black (occupied), 1 white (free), 2 mid grey (unknown / scaled).
    png(dir.path(), "occ.png", 3, 2, |x, _| {
        [0u8, 255, 128][x as usize]
    });
    let base = "image: occ.png\nresolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: 0\n";
    let m = CostMap::load(write(
        dir.path(),
        "t.yaml",
        &format!("{base}mode: trinary\n"),
    ))
    .unwrap();
    assert_eq!(
        (m.get(0, 0), m.get(1, 1), m.get(2, 0)),
        (LETHAL, 0, UNKNOWN)
    );
    let m = CostMap::load(write(dir.path(), "s.yaml", &format!("{base}mode: scale\n"))).unwrap();
    // p = 127/255 = 0.498 → 1 + (0.498 - 0.196)/(0.65 - 0.196)·251 = 168.
    assert_eq!(m.get(2, 1), 168);
    png(dir.path(), "lab.png", 2, 1, |x, _| x as u8);
    let y = "image: lab.png\nresolution: 0.1\norigin: [0, 0, 0]\nmode: labels\nterrain_costs: [10, 200]\n";
    let m = CostMap::load(write(dir.path(), "l.yaml", y)).unwrap();
    assert_eq!(m.data(), &[10, 200]);
    let t = TerrainCostTable { costs: vec![0, 50] };
    let m = CostMap::from_labels(2, 1, 0.1, [0.0, 0.0], &[1, 0], &t).unwrap();
    assert_eq!(m.data(), &[50, 0]);
    assert!(CostMap::from_labels(2, 1, 0.1, [0.0, 0.0], &[2, 0], &t).is_err());
}

#[test]
fn bad_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    png(dir.path(), "a.png", 4, 3, |_, _| 0);
    let d = dir.path();
    let e = err_of(CostMap::load(write(
        d,
        "1.yaml",
        "resolution: 0.1\norigin: [0, 0, 0]\n",
    )));
    assert!(e.contains("missing field `image`"), "{e}");
    let e = err_of(CostMap::load(write(
        d,
        "2.yaml",
        "image: a.png\norigin: [0, 0, 0]\n",
    )));
    assert!(e.contains("missing field `resolution`"), "{e}");
    let e = err_of(CostMap::load(write(
        d,
        "3.yaml",
        "image: a.png\nresolution: .nan\norigin: [0, 0, 0]\nmode: raw\n",
    )));
    assert!(e.contains("resolution"), "{e}");
    let e = err_of(CostMap::load(write(
        d,
        "4.yaml",
        "image: a.png\nresolution: 0.1\norigin: [0, 0]\nmode: raw\n",
    )));
    assert!(e.contains("origin"), "{e}");
    let e = err_of(CostMap::load(write(
        d,
        "5.yaml",
        "image: a.png\nresolution: 0.1\norigin: [0, 0, 0]\nmode: raw\nwidth: 5\nheight: 3\n",
    )));
    assert!(e.contains("width is 5 but image"), "{e}");
    let e = err_of(CostMap::load(write(
        d,
        "6.yaml",
        "image: a.png\nresolution: 0.1\norigin: [0, 0, 0]\nmode: trinary\n",
    )));
    assert!(e.contains("occupied_thresh"), "{e}");
    let e = err_of(CostMap::load(write(
        d,
        "7.yaml",
        "image: a.png\nresolution: 0.1\norigin: [0, 0, 0]\nmode: fancy\n",
    )));
    assert!(e.contains("mode"), "{e}");
    let e = err_of(CostMap::load(write(
        d,
        "8.yaml",
        "image: a.png\nresolution: 0.1\norigin: [0, 0, 0.5]\nmode: raw\n",
    )));
    assert!(e.contains("rotated"), "{e}");
    // A missing image is a file error naming the file and what it is.
    let r = CostMap::load(write(
        d,
        "9.yaml",
        "image: nope.png\nresolution: 0.1\norigin: [0, 0, 0]\nmode: raw\n",
    ));
    assert!(
        matches!(r, Err(Error::File { what: "map image", ref path, .. }) if path.ends_with("nope.png"))
    );
}
