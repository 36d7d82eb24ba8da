//! Maps as ROS map_server saves and reads them: PGM (P5/P2, 8- and 16-bit), PNG with alpha,
//! `negate`, and `trinary`/`scale`/`raw` with their strict thresholds; rsnet's PGM save reloads
//! to map_server's OccupancyGrid values; a map_saver map plans as it is.

use rsnet::planner::costmap::{FREE, LETHAL, UNKNOWN};
use rsnet::planner::map_image::{cost_to_occupancy, occupancy_to_cost};
use rsnet::planner::{CostMap, MapFormat};
use std::path::{Path, PathBuf};

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn yaml(dir: &Path, name: &str, image: &str, mode: &str, extra: &str) -> PathBuf {
    write(
        dir,
        name,
        format!("image: {image}\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nmode: {mode}\n{extra}")
            .as_bytes(),
    )
}

/// Cells of row y = 0 (the image's bottom row) of a one-row image.
fn row(m: &CostMap) -> Vec<u8> {
    (0..m.width()).map(|x| m.get(x, 0)).collect()
}

/// What map_server computes for an 8-bit grey pixel: p = 1 − v/255 (16-bit quantum).
fn p_of(v: u8) -> f64 {
    1.0 - (v as u32 * 257) as f64 / 65535.0
}

#[test]
fn map_saver_trinary_pgm_loads_as_map_server_reads_it() {
    let dir = tempfile::tempdir().unwrap();
    // map_saver's trinary colours: 254 free, 0 occupied, 205 unknown; 2 rows to check flipping.
    let mut pgm = b"P5\n# CREATOR: map_saver\n3 2\n255\n".to_vec();
    pgm.extend_from_slice(&[254, 0, 205, 0, 0, 254]);
    write(dir.path(), "world.pgm", &pgm);
    let y = yaml(
        dir.path(),
        "world.yaml",
        "world.pgm",
        "trinary",
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    );
    let m = CostMap::load(&y).unwrap();
    // Image top row is the map's highest y.
    assert_eq!(row(&m), vec![LETHAL, LETHAL, FREE]);
    assert_eq!(
        (m.get(0, 1), m.get(1, 1), m.get(2, 1)),
        (FREE, LETHAL, UNKNOWN)
    );
    // 205 is p = 50/255 = 0.19608: above free_thresh 0.196 (unknown) but below 0.25, the
    // free_thresh Nav2's map_saver writes by default, where map_server reads it as free.
    let y25 = yaml(
        dir.path(),
        "w25.yaml",
        "world.pgm",
        "trinary",
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    );
    assert_eq!(CostMap::load(&y25).unwrap().get(2, 1), FREE);
    // The same picture as ASCII P2.
    write(
        dir.path(),
        "ascii.pgm",
        b"P2\n3 2\n255\n254 0 205\n0 0 254\n",
    );
    let y2 = yaml(
        dir.path(),
        "ascii.yaml",
        "ascii.pgm",
        "trinary",
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    );
    assert_eq!(CostMap::load(&y2).unwrap(), m);
}

#[test]
fn thresholds_are_strict_both_ways() {
    let dir = tempfile::tempdir().unwrap();
    // Pixels 100 and 101 on either side of p_of(100), 200/201 around p_of(200).
    let mut pgm = b"P5 4 1 255\n".to_vec();
    pgm.extend_from_slice(&[99, 100, 200, 201]);
    write(dir.path(), "e.pgm", &pgm);
    let th = format!(
        "negate: 0\noccupied_thresh: {}\nfree_thresh: {}\n",
        p_of(100),
        p_of(200)
    );
    let m = CostMap::load(yaml(dir.path(), "t.yaml", "e.pgm", "trinary", &th)).unwrap();
    // 99: p > occ → lethal; 100: p == occ → not occupied, not free → unknown; 200: p == free →
    // unknown; 201: p < free → free.
    assert_eq!(row(&m), vec![LETHAL, UNKNOWN, UNKNOWN, FREE]);
    let m = CostMap::load(yaml(dir.path(), "s.yaml", "e.pgm", "scale", &th)).unwrap();
    // scale: at p == occ the linear part gives 100 → lethal; at p == free it gives 0 → free.
    assert_eq!(row(&m), vec![LETHAL, LETHAL, FREE, FREE]);
}

#[test]
fn scale_is_map_server_then_the_static_layer() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "g.pgm", b"P2 3 1 255\n128 180 60\n");
    let th = "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";
    let m = CostMap::load(yaml(dir.path(), "s.yaml", "g.pgm", "scale", th)).unwrap();
    let expect = |v: u8| {
        let p = p_of(v);
        let occ = if p > 0.65 {
            100
        } else if p < 0.196 {
            0
        } else {
            ((p - 0.196) / (0.65 - 0.196) * 100.0).round_ties_even() as i8
        };
        occupancy_to_cost(occ)
    };
    // 128: p = 0.498 → 67 → ⌊67·2.54⌋ = 170; 180: p = 0.294 → 22 → 55; 60: p = 0.765 → lethal.
    assert_eq!(row(&m), vec![expect(128), expect(180), expect(60)]);
    assert_eq!(row(&m), vec![170, 55, LETHAL]);
    // negate (int or bool) flips p: 128 → p = 0.502 → 67 → 170 (symmetric), 180 → 0.706 →
    // lethal, 60 → 0.235 → 9 → 22.
    for n in ["negate: 1", "negate: true"] {
        let t = th.replace("negate: 0", n);
        let m = CostMap::load(yaml(dir.path(), "n.yaml", "g.pgm", "scale", &t)).unwrap();
        assert_eq!(row(&m), vec![170, LETHAL, 22], "{n}");
    }
}

#[test]
fn raw_mode_takes_the_value_and_ignores_negate() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "r.pgm", b"P2 4 1 255\n0 50 100 101\n");
    for n in ["0", "1"] {
        let m = CostMap::load(yaml(
            dir.path(),
            "r.yaml",
            "r.pgm",
            "raw",
            &format!("negate: {n}\n"),
        ))
        .unwrap();
        assert_eq!(row(&m), vec![0, 127, LETHAL, UNKNOWN], "negate {n}");
    }
}

#[test]
fn sixteen_bit_pgm_keeps_its_precision() {
    let dir = tempfile::tempdir().unwrap();
    // raw: round(v/65535·255): 25700 → 100, 25000 → 97.27 → 97, 25800 → 100.39 → 100,
    // 25900 → 100.78 → 101 → unknown.
    let mut pgm = b"P5 4 1 65535\n".to_vec();
    for v in [25700u16, 25000, 25800, 25900] {
        pgm.extend_from_slice(&v.to_be_bytes());
    }
    write(dir.path(), "w.pgm", &pgm);
    let m = CostMap::load(yaml(dir.path(), "w.yaml", "w.pgm", "raw", "")).unwrap();
    assert_eq!(
        row(&m),
        vec![LETHAL, occupancy_to_cost(97), LETHAL, UNKNOWN]
    );
    // trinary on 16-bit: 32767 and 32768 straddle p = 0.5.
    let mut pgm = b"P5 2 1 65535\n".to_vec();
    for v in [32767u16, 32768] {
        pgm.extend_from_slice(&v.to_be_bytes());
    }
    write(dir.path(), "h.pgm", &pgm);
    let m = CostMap::load(yaml(
        dir.path(),
        "h.yaml",
        "h.pgm",
        "trinary",
        "occupied_thresh: 0.5\nfree_thresh: 0.49999\n",
    ))
    .unwrap();
    // 32767: p = 0.500008 > 0.5 → lethal; 32768: p = 0.499992, between → unknown.
    assert_eq!(row(&m), vec![LETHAL, UNKNOWN]);
    // A 16-bit P2 with maxval 1000: 500 → exactly half scale.
    write(dir.path(), "m.pgm", b"P2 1 1 1000\n500\n");
    let m = CostMap::load(yaml(dir.path(), "m.yaml", "m.pgm", "raw", "")).unwrap();
    assert_eq!(row(&m), vec![UNKNOWN]); // round(0.5·255) = 128 > 100
}

#[test]
fn alpha_is_averaged_in_trinary_and_unknown_in_scale() {
    let dir = tempfile::tempdir().unwrap();
    // White fully transparent, white opaque, black half transparent.
    let img = image::GrayAlphaImage::from_raw(3, 1, vec![255, 0, 255, 255, 0, 128]).unwrap();
    img.save(dir.path().join("a.png")).unwrap();
    let th = "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";
    let m = CostMap::load(yaml(dir.path(), "t.yaml", "a.png", "trinary", th)).unwrap();
    // trinary: shade = (3·255 + 0)/4/255 = 0.75 → p = 0.25 → unknown; opaque white → free;
    // (0 + 128)/4/255 = 0.125 → p = 0.875 → lethal.
    assert_eq!(row(&m), vec![UNKNOWN, FREE, LETHAL]);
    let m = CostMap::load(yaml(dir.path(), "s.yaml", "a.png", "scale", th)).unwrap();
    // scale: anything not opaque is unknown.
    assert_eq!(row(&m), vec![UNKNOWN, FREE, UNKNOWN]);
    // RGB pixels average their channels: (255, 0, 0) → p = 2/3, (0, 255, 255) → p = 1/3.
    let rgb = image::RgbImage::from_raw(2, 1, vec![255, 0, 0, 0, 255, 255]).unwrap();
    rgb.save(dir.path().join("c.png")).unwrap();
    let m = CostMap::load(yaml(
        dir.path(),
        "c.yaml",
        "c.png",
        "trinary",
        "occupied_thresh: 0.66\nfree_thresh: 0.34\n",
    ))
    .unwrap();
    assert_eq!(row(&m), vec![LETHAL, FREE]);
    let g = image::RgbImage::from_raw(1, 1, vec![0, 255, 0]).unwrap();
    g.save(dir.path().join("g.png")).unwrap();
    let m = CostMap::load(yaml(
        dir.path(),
        "g.yaml",
        "g.png",
        "trinary",
        "occupied_thresh: 0.65\nfree_thresh: 0.3\n",
    ))
    .unwrap();
    // mean: p = 2/3 > 0.65 → lethal; luma (0.587) would give p = 0.413 → unknown.
    assert_eq!(row(&m), vec![LETHAL]);
}

#[test]
fn pgm_save_is_what_map_server_loads() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = CostMap::new(256, 2, 0.05, [-1.5, 2.0]).unwrap();
    for x in 0..256 {
        m.set(x, 0, x as u8);
        m.set(x, 1, (255 - x) as u8);
    }
    let y = dir.path().join("out.yaml");
    m.save_as(&y, MapFormat::MapServerPgm).unwrap();
    let text = std::fs::read_to_string(&y).unwrap();
    for key in [
        "image: out.pgm",
        "mode: raw",
        "resolution: 0.05",
        "origin: [-1.5, 2, 0.0]",
        "negate: 0",
        "occupied_thresh: 0.65",
        "free_thresh: 0.25",
    ] {
        assert!(text.contains(key), "{key} missing from\n{text}");
    }
    // The PGM's pixels are the OccupancyGrid values (255 unknown), top row = highest y.
    let pgm = std::fs::read(dir.path().join("out.pgm")).unwrap();
    let header = b"P5\n# rsnet\n256 2\n255\n";
    assert_eq!(&pgm[..header.len()], header);
    let px = &pgm[header.len()..];
    assert_eq!(px.len(), 512);
    for x in 0..256 {
        let o = cost_to_occupancy(x as u8);
        assert_eq!(px[256 + x], if o < 0 { 255 } else { o as u8 }, "cost {x}");
    }
    assert_eq!(
        (px[256], px[256 + 253], px[256 + 254], px[256 + 255]),
        (0, 99, 100, 255)
    );
    // Loading it back (as map_server + the static layer would) gives each cost through both
    // tables: lethal/unknown/free survive exactly.
    let back = CostMap::load(&y).unwrap();
    assert_eq!((back.width(), back.height()), (256, 2));
    assert_eq!(back.origin(), [-1.5, 2.0]);
    for x in 0..256 {
        assert_eq!(
            back.get(x, 0),
            occupancy_to_cost(cost_to_occupancy(x as u8))
        );
    }
    assert_eq!(
        (back.get(0, 0), back.get(254, 0), back.get(255, 0)),
        (FREE, LETHAL, UNKNOWN)
    );
    // The default (rsnet's own) format stays lossless.
    m.save(dir.path().join("n.yaml")).unwrap();
    assert_eq!(CostMap::load(dir.path().join("n.yaml")).unwrap(), m);
}

#[test]
fn bad_map_images_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let th = "occupied_thresh: 0.65\nfree_thresh: 0.25\n";
    let cases: &[(&str, &[u8], &str)] = &[
        ("trunc.pgm", b"P5 4 4 255\n\x00\x00", "truncated"),
        ("big.pgm", b"P5 40001 2 255\n", "limit"),
        ("maxval.pgm", b"P5 1 1 70000\n\x00", "maxval"),
        ("over.pgm", b"P2 1 1 10\n11\n", "above maxval"),
        ("short.pgm", b"P2 2 1 255\n1\n", "missing"),
    ];
    for (name, bytes, want) in cases {
        write(dir.path(), name, bytes);
        let e = CostMap::load(yaml(dir.path(), "b.yaml", name, "trinary", th))
            .unwrap_err()
            .to_string();
        assert!(e.contains(name) && e.contains(want), "{name}: {e}");
    }
    // rsnet's own modes need 8-bit grey pixels.
    write(dir.path(), "w.pgm", b"P2 1 1 65535\n300\n");
    let e = CostMap::load(yaml(dir.path(), "c.yaml", "w.pgm", "costmap_2d", ""))
        .unwrap_err()
        .to_string();
    assert!(e.contains("8-bit"), "{e}");
}

#[test]
fn a_map_saver_map_plans_as_it_is() {
    let dir = tempfile::tempdir().unwrap();
    // 60 × 40 cells of 0.1 m, free with an occupied wall (x = 3 m) leaving a gap at the top.
    let (w, h) = (60usize, 40usize);
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for r in 0..h {
        for c in 0..w {
            pgm.push(if c == 30 && r >= 10 { 0 } else { 254 });
        }
    }
    write(dir.path(), "world.pgm", &pgm);
    let y = write(
        dir.path(),
        "world.yaml",
        b"image: world.pgm\nmode: trinary\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    );
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .args([
            "plan",
            "--backend",
            "cpu",
            "--map",
            y.to_str().unwrap(),
            "--start",
            "1,1,0",
            "--goal",
            "5,1",
            "--iters",
            "5",
            "--samples",
            "256",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert!(
        v["trajectory"].as_array().is_some_and(|t| t.len() > 1),
        "{v}"
    );
}
