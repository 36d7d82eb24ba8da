//! The GPU robot loop (`rsnet::gpu_loop`) against the host path, on a seeded frame: the cost
//! grid the kernels paint equals the CPU's cell for cell and the planner's control equals
//! the CPU planner's (|Δv|, |Δω| ≤ 1e-3 per step and min cost within 1e-4 relative, the
//! tolerance of the GPU-vs-CPU planner tests); and each new kernel on its own against the
//! CPU function it mirrors (fusion, cost rules, OOD score).
//!
//! Kept small for lavapipe: a 320 × 192 synthetic frame in 96-px grid cells, 40-px crops
//! (≤ 4 a segment, 20 in all) through a 64-px seeded network, 256 samples × 40 steps.

mod common;

use rsnet::backend::Outputs;
use rsnet::gpu_loop::kernels::{ood_above, CostTerms};
use rsnet::gpu_loop::{ops, GpuRobotLoop, HostLoop, LoopOptions};
use rsnet::model::config::{BANDS, XF_STATS};
use rsnet::model::{HeadSpec, Params};
use rsnet::ood::OodStats;
use rsnet::perception::camera::Camera;
use rsnet::perception::crops::{fuse, CropOutput};
use rsnet::perception::ground::{GroundRect, Projection};
use rsnet::perception::pipeline::{synthetic_frame, FrameOptions, Segments};
use rsnet::perception::points::GroundParams;
use rsnet::perception::segments::Segmentation;
use rsnet::perception::{CostRules, MapOptions, SegmentResult, TerrainMaps};
use rsnet::planner::{PlannerConfig, State};
use rsnet::weights::{Weights, WeightsMeta};
use rsnet::BackendChoice;

const LABELS: [&str; 4] = ["asphalt", "grass", "sand", "soil"];

fn weights() -> Weights {
    let params = Params::seeded(
        1234,
        64,
        HeadSpec {
            terrain: Some(4),
            friction: true,
        },
    )
    .unwrap();
    Weights {
        meta: WeightsMeta {
            labels: Some(LABELS.map(String::from).to_vec()),
            trained: false,
            source: "seeded-v1 seed 1234 (test)".into(),
            input_size: 64,
            extra: Default::default(),
        },
        params,
        origin: "built-in".into(),
    }
}

fn options(w: &Weights) -> LoopOptions {
    let camera = Camera::pinhole(
        250.0,
        250.0,
        160.0,
        96.0,
        (320, 192),
        1.0,
        30f64.to_radians(),
    )
    .unwrap();
    LoopOptions {
        frame: FrameOptions {
            segments: Segments::Grid(96),
            map: MapOptions {
                patch_px: 40,
                crops: 4,
                max_segments: 5,
                batch: 64,
            },
            rules: rules(w),
            projection: Projection::Camera {
                camera: Box::new(camera),
                grid: GroundRect::ahead(6.0, 2.0, 0.05),
            },
            points: None,
            ground: GroundParams::default(),
        },
        planner: PlannerConfig {
            samples: 256,
            horizon: 40,
            seed: 5,
            shift: false,
            // The robot loop's map lives on the device: it returns the mean, so the CPU
            // path compared with it must too.
            best_sample_fallback: false,
            // Nor can it free the blind zone or search a global path on the host.
            blind_radius: 0.0,
            w_path_follow: 0.0,
            ..PlannerConfig::default()
        },
        iters: 3,
    }
}

/// The class costs, with unclassified pixels (200) and OOD outliers (lethal) told apart from
/// unseen cells (255), so the grid shows every branch of the cost and paint kernels (the
/// untrained network calls every crop one class; the class table is tested on its own).
fn rules(w: &Weights) -> CostRules {
    let mut r = CostRules::for_labels(w.meta.labels.as_ref().unwrap(), &[]).unwrap();
    r.unclassified = 200;
    r.outlier = Some(254);
    r
}

/// The weights with OOD statistics fitted on this frame's own crops (their x_f statistics,
/// classes assigned round-robin), and the outlier threshold put in the widest gap between
/// the segments' fused scores, so some segments are outliers and none is near the line.
fn weights_with_ood(image: &rsnet::Rgb8) -> (Weights, f64) {
    let mut w = weights();
    let opts = options(&w);
    let mut host = HostLoop::new(&w, BackendChoice::Cpu, opts.clone(), (320, 192)).unwrap();
    let frame = host
        .step(image, State::default(), [4.0, 0.0])
        .unwrap()
        .frame
        .unwrap();
    // Recompute the crops' statistics on the CPU engine.
    let mut engine = rsnet::Engine::new(w.clone(), BackendChoice::Cpu).unwrap();
    let crops: Vec<_> = frame
        .maps
        .segments
        .iter()
        .flat_map(|s| s.crops.clone())
        .collect();
    let imgs: Vec<_> = crops
        .iter()
        .map(|&sq| rsnet::perception::crop(image, sq).unwrap())
        .collect();
    let out = engine.run_images(&imgs).unwrap();
    let n = crops.len();
    let classes: Vec<usize> = (0..n).map(|i| i % 4).collect();
    let mut st = OodStats::fit(
        &out.raw.xf_stats,
        &classes,
        LABELS.map(String::from).to_vec(),
        0.99,
    )
    .unwrap();
    // Fused scores per segment (as the host fuses them), then the threshold.
    let scores: Vec<f32> = (0..n).map(|i| st.score(out.xf_stats(i)).unwrap()).collect();
    let mut at = 0;
    let mut seg_scores = Vec::new();
    for s in frame.maps.segments.iter().filter(|s| !s.crops.is_empty()) {
        let m = s.crops.len();
        seg_scores.push(scores[at..at + m].iter().map(|&x| x as f64).sum::<f64>() / m as f64);
        at += m;
    }
    seg_scores.sort_by(f64::total_cmp);
    let (gap, mid) = seg_scores
        .windows(2)
        .map(|p| (p[1] - p[0], 0.5 * (p[0] + p[1])))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap();
    eprintln!("segment OOD scores {seg_scores:?}: threshold {mid} in a gap of {gap}");
    assert!(gap > 0.05, "the seed gives no clear OOD threshold");
    st.train_p99 = mid;
    st.train_p95 = mid;
    w.meta
        .extra
        .insert("ood".into(), serde_json::to_string(&st).unwrap());
    (w, gap)
}

#[test]
fn gpu_loop_grid_and_control_equal_the_cpu_path() {
    let Some(ctx) = common::gpu() else { return };
    let image = synthetic_frame(320, 192).unwrap();
    let (w, _) = weights_with_ood(&image);
    let opts = options(&w);
    let start = State {
        x: 0.5,
        y: 0.1,
        theta: 0.05,
    };
    let goal = [4.0, -0.5];
    let mut cpu = HostLoop::new(&w, BackendChoice::Cpu, opts.clone(), (320, 192)).unwrap();
    let mut gpu = GpuRobotLoop::new(&w, ctx, opts.clone(), (320, 192)).unwrap();
    for frame_no in 0..2 {
        let want = cpu.step(&image, start, goal).unwrap();
        // The first frame saves (grid and maps read back); the second reads the plan only.
        let save = frame_no == 0;
        let got = gpu.step(&image, start, goal, save).unwrap();
        let wf = want.frame.as_ref().unwrap();
        // Labels must not be a coin toss between the CPU and GPU networks' rounding.
        for s in wf.maps.segments.iter().filter(|s| s.classified()) {
            let mut p = s.probabilities.clone().unwrap();
            p.sort_by(|a, b| b.total_cmp(a));
            assert!(
                p[0] - p[1] > 1e-4,
                "segment {} label margin {}",
                s.id,
                p[0] - p[1]
            );
        }
        assert!(wf.maps.outliers() > 0 && wf.maps.outliers() < wf.maps.classified());
        if save {
            let gf = got.frame.as_ref().unwrap();
            let (a, b) = (gf.layers.cost.data(), wf.layers.cost.data());
            let differ = a.iter().zip(b).filter(|(x, y)| x != y).count();
            assert_eq!(differ, 0, "{differ} of {} cells differ", a.len());
            assert_eq!(gf.layers.cost, wf.layers.cost);
            // Painted by the kernels = the host's rule on the GPU network's own outputs.
            assert_eq!(rsnet::gpu_loop::host_grid(gf, &opts.frame), gf.layers.cost);
            let kinds: std::collections::BTreeSet<u8> = a.iter().copied().collect();
            let labels: Vec<_> = wf.maps.segments.iter().map(|s| s.label).collect();
            eprintln!("grid costs present: {kinds:?}, segment labels {labels:?}");
            assert!(
                kinds.len() >= 4,
                "the grid is too uniform to test: {kinds:?}"
            );
            for (g, c) in gf.maps.segments.iter().zip(&wf.maps.segments) {
                assert_eq!(
                    (g.label, g.outlier),
                    (c.label, c.outlier),
                    "segment {}",
                    g.id
                );
            }
        } else {
            assert!(got.frame.is_none());
            // stats block + 2·T floats of controls + 2·T of the best sample's (the
            // best-sample fallback) + the status word.
            assert_eq!(got.readback_bytes, 16 + 4 * 40 * 4 + 4);
        }
        let (pc, pg) = (&want.plan, &got.plan);
        assert!(
            (pc.min_cost - pg.min_cost).abs() <= 1e-4 * pc.min_cost.abs().max(1.0),
            "frame {frame_no}: min cost cpu {} gpu {}",
            pc.min_cost,
            pg.min_cost
        );
        for (t, (a, b)) in pc.controls.iter().zip(&pg.controls).enumerate() {
            assert!(
                (a.v - b.v).abs() <= 1e-3 && (a.w - b.w).abs() <= 1e-3,
                "frame {frame_no} step {t}: cpu {a:?} gpu {b:?}"
            );
        }
        assert_eq!(pc.cycle, pg.cycle);
        eprintln!(
            "frame {frame_no}: control cpu {:?} gpu {:?}, readback {} B, {:.1} ms",
            pc.control, pg.control, got.readback_bytes, got.ms.total
        );
    }
}

fn rng(seed: u32, i: u32) -> f32 {
    (rsnet::rng::hash4(seed, i, 0, 0) >> 8) as f32 / 16_777_216.0
}

/// `n` crops of random outputs (probabilities a softmax of random logits).
fn random_outputs(n: usize, k: usize, seed: u32) -> Outputs {
    let mut probs = Vec::new();
    for c in 0..n {
        let l: Vec<f32> = (0..k)
            .map(|j| 4.0 * rng(seed, (c * k + j) as u32))
            .collect();
        let z: f32 = l.iter().map(|x| x.exp()).sum();
        probs.extend(l.iter().map(|x| x.exp() / z));
    }
    Outputs {
        batch: n,
        spectrum: (0..n * BANDS).map(|i| rng(seed + 1, i as u32)).collect(),
        terrain_probs: Some(probs),
        friction: Some((0..n).map(|i| rng(seed + 2, i as u32)).collect()),
        xf_stats: (0..n * XF_STATS).map(|i| rng(seed + 3, i as u32)).collect(),
    }
}

#[test]
fn fusion_kernel_equals_the_cpu_fusion() {
    let Some(ctx) = common::gpu() else { return };
    let (n, k) = (11, 6);
    let out = random_outputs(n, k, 3);
    let scores: Vec<f32> = (0..n).map(|i| 40.0 * rng(9, i as u32) - 10.0).collect();
    let table = [(0u32, 3u32), (3, 1), (4, 0), (4, 4), (8, 3)];
    let (got, status) = ops::fuse(&ctx, &out, &table, Some(&scores)).unwrap();
    assert_eq!(status, 0);
    let ulps = |a: f32, b: f32| (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs();
    let mut worst = 0;
    for (&(first, count), g) in table.iter().zip(&got) {
        assert_eq!(g.crops, count);
        if count == 0 {
            assert_eq!(g.label, None);
            continue;
        }
        let crops: Vec<CropOutput> = (first as usize..(first + count) as usize)
            .map(|c| CropOutput {
                spectrum: &out.spectrum[c * BANDS..(c + 1) * BANDS],
                probabilities: Some(&out.terrain_probs.as_ref().unwrap()[c * k..(c + 1) * k]),
                friction: Some(out.friction.as_ref().unwrap()[c]),
                ood: Some(scores[c]),
            })
            .collect();
        let f = fuse(&crops);
        assert_eq!(g.label, f.label, "segment at crop {first}");
        let want = f.probabilities.unwrap();
        for (a, b) in g.probabilities.iter().zip(&want) {
            worst = worst.max(ulps(*a, *b));
        }
        worst = worst.max(ulps(g.friction, f.friction.unwrap()));
        worst = worst.max(ulps(g.ood, f.ood.unwrap()));
    }
    eprintln!("fusion: worst difference {worst} ulp");
    assert!(
        worst <= 1,
        "fused means {worst} ulp from the CPU's (f64) means"
    );
    // A non-finite spectrum is counted, as the CPU path refuses it.
    let mut bad = out.clone();
    bad.spectrum[5 * BANDS + 17] = f32::NAN;
    let (_, status) = ops::fuse(&ctx, &bad, &table, Some(&scores)).unwrap();
    assert_eq!(status, 1);
}

#[test]
fn cost_kernel_equals_the_cost_rules() {
    let Some(ctx) = common::gpu() else { return };
    let labels: Vec<String> = LABELS.map(String::from).to_vec();
    let p99 = 20.916853101751187;
    let t = ood_above(p99);
    // (label, crops, ood score): classified, unclassified, outliers at and around the line.
    let cases = [
        (Some(0), 2, 0.0f32),
        (Some(1), 1, t),
        (Some(2), 4, t.next_up()),
        (Some(3), 3, 100.0),
        (None, 0, 0.0),
        (Some(2), 2, -5.0),
    ];
    for outlier_rule in [Some(255u8), None] {
        let mut rules = CostRules::for_labels(&labels, &[("grass".into(), 40)]).unwrap();
        rules.outlier = outlier_rule;
        let fused: Vec<ops::FusedSegment> = cases
            .iter()
            .map(|&(l, c, o)| ops::FusedSegment {
                probabilities: vec![0.25; 4],
                friction: 0.5,
                ood: o,
                label: if c == 0 { None } else { l },
                crops: c,
            })
            .collect();
        let terms = CostTerms {
            unclassified: rules.unclassified,
            outlier: rules.outlier,
            ood_above: Some(t),
        };
        let got = ops::costs(&ctx, &fused, &rules.class_costs, terms).unwrap();
        // The CPU rule, on maps of one pixel per segment.
        let seg = Segmentation::from_ids(cases.len(), 1, (0..cases.len() as u32).collect());
        let segments = cases
            .iter()
            .enumerate()
            .map(|(id, &(l, c, o))| SegmentResult {
                id,
                mask_value: id as u32,
                area: 1,
                square: None,
                crops: Vec::new(),
                skipped: None,
                spectrum_index: (c > 0).then_some(id),
                label: l,
                probabilities: None,
                friction: None,
                friction_lo: None,
                ood: Some(o),
                outlier: c > 0 && f64::from(o) > p99,
                spread: None,
            })
            .collect();
        let maps = TerrainMaps {
            segmentation: seg,
            segments,
            spectra: Vec::new(),
            labels: Some(labels.clone()),
            ood_threshold: Some(p99),
        };
        let want: Vec<u8> = (0..cases.len()).map(|x| rules.cost(&maps, x, 0)).collect();
        assert_eq!(got, want, "outliers cost {outlier_rule:?}");
    }
}

#[test]
fn ood_kernel_equals_the_cpu_score() {
    let Some(ctx) = common::gpu() else { return };
    let n = 40;
    let out = random_outputs(n, 4, 21);
    let classes: Vec<usize> = (0..n).map(|i| i % 4).collect();
    let st = OodStats::fit(
        &out.xf_stats,
        &classes,
        LABELS.map(String::from).to_vec(),
        0.99,
    )
    .unwrap();
    let got = ops::ood_scores(&ctx, &out, &st).unwrap();
    let mut worst = 0f32;
    for (i, g) in got.iter().enumerate() {
        let want = st
            .score(&out.xf_stats[i * XF_STATS..(i + 1) * XF_STATS])
            .unwrap();
        worst = worst.max((g - want).abs() / want.abs().max(1.0));
    }
    eprintln!(
        "OOD score (k = {}): worst difference {worst:.2e} × max(1, |score|)",
        st.k
    );
    assert!(worst <= 1e-4, "{worst}");
    // The bundled weights' statistics (k = 86, six classes), on statistics spread around the
    // training mean as real crops' are.
    let w = rsnet::weights::load_default().unwrap();
    let st = OodStats::from_meta(&w.meta).unwrap().unwrap();
    let mut out = random_outputs(8, 4, 33);
    for (i, v) in out.xf_stats.iter_mut().enumerate() {
        let j = i % XF_STATS;
        *v = (st.mean[j] + st.scale[j] * (3.0 * rng(34, i as u32) as f64 - 1.5)) as f32;
    }
    let got = ops::ood_scores(&ctx, &out, &st).unwrap();
    let mut worst = 0f32;
    for (i, g) in got.iter().enumerate() {
        let want = st
            .score(&out.xf_stats[i * XF_STATS..(i + 1) * XF_STATS])
            .unwrap();
        worst = worst.max((g - want).abs() / want.abs().max(1.0));
    }
    eprintln!(
        "OOD score (bundled, k = {}): worst difference {worst:.2e} × max(1, |score|)",
        st.k
    );
    assert!(worst <= 1e-4, "{worst}");
}

#[test]
fn a_lost_device_is_an_error_under_gpu_and_the_cpu_path_under_auto() {
    use rsnet::gpu::{FailureKind, GpuContext};
    use rsnet::gpu_loop::RobotLoop;
    if common::gpu().is_none() {
        return;
    }
    // A private device (this test breaks it).
    let ctx = std::sync::Arc::new(GpuContext::new().unwrap());
    let image = synthetic_frame(320, 192).unwrap();
    let w = weights();
    let opts = options(&w);
    let (start, goal) = (
        State {
            x: 0.5,
            y: 0.0,
            theta: 0.0,
        },
        [4.0, 0.5],
    );
    let size = (320, 192);
    let mut forced =
        RobotLoop::on(&w, BackendChoice::Gpu, Ok(ctx.clone()), opts.clone(), size).unwrap();
    let mut auto =
        RobotLoop::on(&w, BackendChoice::Auto, Ok(ctx.clone()), opts.clone(), size).unwrap();
    let mut cpu = HostLoop::new(&w, BackendChoice::Cpu, opts.clone(), size).unwrap();
    assert_eq!(auto.backend(), rsnet::Backend::Gpu);
    let first = auto.step(&image, start, goal, false).unwrap();
    assert!(first.note.is_none());
    cpu.step(&image, start, goal).unwrap();
    ctx.device.destroy();
    let err = forced
        .step(&image, start, goal, false)
        .expect_err("a lost device must not plan");
    assert_eq!(err.gpu_kind(), Some(FailureKind::DeviceLost), "{err}");
    let redone = auto.step(&image, start, goal, false).unwrap();
    let note = redone.note.clone().expect("the fallback says so");
    eprintln!("auto after destroy: {note}");
    assert!(
        note.contains("device lost") && note.contains("CPU"),
        "{note}"
    );
    assert_eq!(auto.backend(), rsnet::Backend::Cpu);
    // The CPU took over the warm start: the second frame the CPU path plans.
    let want = cpu.step(&image, start, goal).unwrap();
    assert_eq!(want.plan.cycle, redone.plan.cycle);
    for (a, b) in want.plan.controls.iter().zip(&redone.plan.controls) {
        assert!(
            (a.v - b.v).abs() <= 1e-3 && (a.w - b.w).abs() <= 1e-3,
            "{a:?} {b:?}"
        );
    }
}

/// `rsnet navigate --backend gpu` runs the loop and writes the files `--backend cpu` writes,
/// with the same cost map byte for byte (the bundled weights, one 64-px crop a segment).
#[test]
fn navigate_on_the_gpu_writes_the_cpu_paths_cost_map() {
    if common::gpu().is_none() {
        return;
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let img = synthetic_frame(320, 192).unwrap();
    let ip = dir.path().join("frame.png");
    image::RgbImage::from_raw(320, 192, img.data.clone())
        .unwrap()
        .save(&ip)
        .unwrap();
    let run = |backend: &str| {
        let out = dir.path().join(backend);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rsnet"))
            .current_dir(root)
            .args([
                "navigate",
                ip.to_str().unwrap(),
                "--camera",
                "250,250,160,96,1.0,30",
                "--ground",
                "6,2,0.05",
                "--goal",
                "4,0",
                "--start",
                "0.5,0,0",
                "--segmenter",
                "grid",
                "--cell",
                "96",
                "--crops",
                "1",
                "--iters",
                "2",
                "--samples",
                "128",
                "--horizon",
                "40",
                "--backend",
                backend,
                // What the robot loop (device map) cannot do, off on both paths.
                "--no-best-sample-fallback",
                "--blind-radius",
                "0",
                "--no-global-path",
                "-o",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let last = String::from_utf8(o.stdout).unwrap();
        let s: serde_json::Value = serde_json::from_str(last.lines().last().unwrap()).unwrap();
        (out, s)
    };
    let (gpu_dir, g) = run("gpu");
    let (cpu_dir, c) = run("cpu");
    assert_eq!(g["gpu_loop"], true, "{g}");
    assert_eq!(c["gpu_loop"], false, "{c}");
    // stats block + 4·T floats (navigate keeps the best sample) + the grid, the crops'
    // outputs and the status word: one readback.
    assert!(
        g["readback_bytes"].as_u64().unwrap() > 16 + 4 * 40 * 4,
        "{g}"
    );
    for f in [
        "costmap.png",
        "layer_cost.npy",
        "label_ids.png",
        "segment_ids.png",
    ] {
        assert_eq!(
            std::fs::read(gpu_dir.join(f)).unwrap(),
            std::fs::read(cpu_dir.join(f)).unwrap(),
            "{f} differs"
        );
    }
    for f in ["plan.png", "overlay.png", "plan.json", "segments.json"] {
        assert!(gpu_dir.join(f).is_file(), "{f}");
    }
    let (gc, cc) = (&g["control"], &c["control"]);
    for k in ["v", "w"] {
        let d = (gc[k].as_f64().unwrap() - cc[k].as_f64().unwrap()).abs();
        assert!(d <= 1e-3, "control {k}: gpu {gc} cpu {cc}");
    }
}
