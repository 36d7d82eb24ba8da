//! The whole network, GPU against the CPU path (the oracle): spectrum max abs error
//! ≤ 1e-3 × max|ref| and the same terrain labels, at 64² for batches 1, 3 and 16 (with both
//! heads), at 224² for batch 1, with the pass chunked, and from weights files in f16 and f32.
//!
//! Tolerances (docs/gpu.md, "Tolerances and fast math"): spectrum and x_f statistics
//! ≤ 1e-3 × max|ref|, terrain probabilities ≤ 1e-3 absolute, friction ≤ 1e-3 × max|ref|.
//! lavapipe lands near 1e-6 relative; the margin is for drivers that reassociate sums or
//! approximate exp and division (Metal's fast math, wgpu's default there): a few ulp per
//! operation, some 1e-5 relative over a 1152-long reduction at worst. Labels are compared
//! only where the CPU's top-two margin exceeds twice the probability tolerance: a closer
//! pair may swap under any rounding, and where the margin is wider the probability bound
//! already forbids a swap — so the check is exact where it is meaningful.

mod common;

use rsnet::cpu::{CpuNet, Outputs, Workspace};
use rsnet::gpu::tiling::TileSet;
use rsnet::gpu::{GpuNet, GpuNetOptions, ShaderChecks};
use rsnet::model::fold::Folded;
use rsnet::model::{HeadSpec, Params};

const HEADS: HeadSpec = HeadSpec {
    terrain: Some(4),
    friction: true,
};

/// A deterministic input in roughly the normalised range.
fn input(batch: usize, side: usize, seed: u32) -> Vec<f32> {
    (0..batch * 3 * side * side)
        .map(|i| {
            let h = rsnet::rng::hash4(seed, i as u32, 7, 11);
            rsnet::rng::unit_f32(h) * 2.0 - 1.0
        })
        .collect()
}

fn max_err(got: &[f32], want: &[f32]) -> (f32, f32) {
    assert_eq!(got.len(), want.len());
    let m = want.iter().fold(0f32, |m, x| m.max(x.abs()));
    let e = got
        .iter()
        .zip(want)
        .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    (e, m)
}

/// The terrain probabilities' tolerance (absolute).
const PROB_TOL: f32 = 1e-3;

/// Each patch's label and the margin between its two most probable classes.
fn labels(o: &Outputs) -> Vec<(usize, f32)> {
    let p = o.terrain_probs.as_ref().unwrap();
    let k = p.len() / o.batch;
    p.chunks(k)
        .map(|r| {
            let best = (0..k).max_by(|&a, &b| r[a].total_cmp(&r[b])).unwrap();
            let second = (0..k)
                .filter(|&j| j != best)
                .map(|j| r[j])
                .fold(f32::NEG_INFINITY, f32::max);
            (best, r[best] - second)
        })
        .collect()
}

fn compare(what: &str, gpu: &Outputs, cpu: &Outputs) {
    assert_eq!(gpu.batch, cpu.batch);
    let (e, m) = max_err(&gpu.spectrum, &cpu.spectrum);
    eprintln!(
        "{what}: spectrum max|ref| {m:.4} max err {e:.3e} ({:.2e} rel)",
        e / m
    );
    assert!(m > 0.0, "{what}: reference spectrum is all zero");
    assert!(e <= 1e-3 * m, "{what}: spectrum error {e} > 1e-3 × {m}");
    assert_eq!(
        gpu.xf_stats.len(),
        cpu.xf_stats.len(),
        "{what}: x_f statistics"
    );
    let (e, m) = max_err(&gpu.xf_stats, &cpu.xf_stats);
    eprintln!("{what}: x_f statistics max|ref| {m:.4} max err {e:.3e}");
    assert!(
        m > 0.0 && e <= 1e-3 * m,
        "{what}: x_f statistics error {e} > 1e-3 × {m}"
    );
    if let (Some(g), Some(c)) = (&gpu.terrain_probs, &cpu.terrain_probs) {
        let (e, _) = max_err(g, c);
        eprintln!("{what}: terrain probs max err {e:.3e}");
        assert!(e <= PROB_TOL, "{what}: terrain probabilities differ by {e}");
        let (lg, lc) = (labels(gpu), labels(cpu));
        let mut compared = 0;
        for (i, (&(g, _), &(c, margin))) in lg.iter().zip(&lc).enumerate() {
            if margin > 2.0 * PROB_TOL {
                assert_eq!(
                    g, c,
                    "{what}: patch {i}: label {g} vs {c} (margin {margin})"
                );
                compared += 1;
            }
        }
        eprintln!(
            "{what}: {compared}/{} labels compared (top-2 margin > {})",
            lg.len(),
            2.0 * PROB_TOL
        );
        // Seeded heads give well-separated classes: a check that compared nothing is a
        // broken check.
        assert!(
            compared * 2 >= lg.len(),
            "{what}: only {compared} labels had a margin"
        );
    }
    if let (Some(g), Some(c)) = (&gpu.friction, &cpu.friction) {
        let (e, m) = max_err(g, c);
        eprintln!("{what}: friction max err {e:.3e}");
        assert!(e <= 1e-3 * m.max(1e-3), "{what}: friction differs by {e}");
    }
}

fn run_both(p: &Params, batches: &[usize], chunk: Option<usize>) {
    let Some(ctx) = common::gpu() else { return };
    let f = Folded::new(p);
    let cpu = CpuNet::new(&f);
    let mut gpu = GpuNet::new(ctx, &f).unwrap();
    if let Some(c) = chunk {
        gpu.set_max_chunk(c);
    }
    let mut ws = Workspace::default();
    for &b in batches {
        let x = input(b, p.input_size, b as u32);
        let t = std::time::Instant::now();
        let g = gpu.forward(&x, b).unwrap();
        let st = gpu.last_stats();
        eprintln!(
            "{}² batch {b}: GPU {:.2} s, {} pass(es), {} dispatches per pass, kernel {:?} ms",
            p.input_size,
            t.elapsed().as_secs_f64(),
            st.passes,
            st.dispatches_per_pass,
            st.kernel_ms
        );
        let c = cpu.forward(&mut ws, &x, b, None);
        compare(&format!("{}² batch {b}", p.input_size), &g, &c);
    }
}

#[test]
fn gpu_matches_cpu_at_64_batches_1_3_16() {
    let p = Params::seeded(1234, 64, HEADS).unwrap();
    run_both(&p, &[1, 3, 16], None);
}

#[test]
fn gpu_matches_cpu_at_224_batch_1() {
    let p = Params::seeded(1234, 224, HeadSpec::default()).unwrap();
    run_both(&p, &[1], None);
}

#[test]
fn chunked_batches_match_unchunked() {
    // Chunks of 2: batch 5 runs as 2 + 2 + 1 (GEMV and the reused plan both exercised).
    let p = Params::seeded(77, 64, HEADS).unwrap();
    run_both(&p, &[5], Some(2));
}

#[test]
fn trusted_and_checked_shaders_both_match_the_cpu() {
    // The trusted modules (no runtime bounds checks, workgroup memory not zeroed) against
    // wgpu's checked ones: both equal the CPU oracle, and each other to float rounding (the
    // checks clamp indices that are already in bounds, so nothing may change).
    let Some(ctx) = common::gpu() else { return };
    let p = Params::seeded(99, 64, HEADS).unwrap();
    let f = Folded::new(&p);
    let x = input(3, 64, 21);
    let c = CpuNet::new(&f).forward(&mut Workspace::default(), &x, 3, None);
    let mut outs = Vec::new();
    for checks in [ShaderChecks::Trusted, ShaderChecks::Checked] {
        let opts = GpuNetOptions {
            checks: Some(checks),
            ..GpuNetOptions::default()
        };
        let mut g = GpuNet::with_options(ctx.clone(), &f, opts).unwrap();
        assert_eq!(g.shader_checks(), checks);
        let o = g.forward(&x, 3).unwrap();
        compare(checks.name(), &o, &c);
        outs.push(o);
    }
    let (e, m) = max_err(&outs[0].spectrum, &outs[1].spectrum);
    eprintln!("trusted vs checked: spectrum max err {e:.3e} of {m:.4}");
    assert!(e <= 1e-5 * m, "trusted and checked spectra differ by {e}");
}

#[test]
fn small_tiles_and_split_k_match_the_cpu() {
    // The 128-invocation / 8 KiB tiles (what a board below 256 invocations or 16 KiB gets),
    // forced here; split-K with the discrete-card target (264 workgroups), which splits
    // every 3×3 conv, reduce1/2 and the batch-5 FC GEMMs at 64²; and both together. Each
    // equals the CPU at batch 1 (GEMV heads) and 5 (GEMM heads) within the network
    // tolerances, and the split passes record more dispatches with more workgroups.
    let Some(ctx) = common::gpu() else { return };
    let p = Params::seeded(4242, 64, HEADS).unwrap();
    let f = Folded::new(&p);
    let cpu = CpuNet::new(&f);
    let mut ws = Workspace::default();
    let mut plain = std::collections::HashMap::new();
    for (tiles, target) in [
        (TileSet::Standard, 1),
        (TileSet::Small, 1),
        (TileSet::Standard, 264),
        (TileSet::Small, 264),
    ] {
        let opts = GpuNetOptions {
            tiles: Some(tiles),
            target_workgroups: Some(target),
            ..GpuNetOptions::default()
        };
        let mut g = GpuNet::with_options(ctx.clone(), &f, opts).unwrap();
        assert_eq!(g.tiling().set, tiles);
        for b in [1, 5] {
            let x = input(b, 64, 100 + b as u32);
            let o = g.forward(&x, b).unwrap();
            let st = g.last_stats();
            let what = format!("{} tiles, target {target}, batch {b}", tiles.name());
            eprintln!(
                "{what}: {} dispatches, {} workgroups (median {}, min {})",
                st.dispatches_per_pass,
                st.workgroups_per_pass,
                st.median_workgroups,
                st.min_workgroups
            );
            compare(&what, &o, &cpu.forward(&mut ws, &x, b, None));
            if target == 1 {
                plain.insert((tiles, b), st);
            } else {
                let base = plain[&(tiles, b)];
                assert!(
                    st.dispatches_per_pass > base.dispatches_per_pass
                        && st.workgroups_per_pass > base.workgroups_per_pass
                        && st.median_workgroups > base.median_workgroups,
                    "{what}: {st:?} vs unsplit {base:?}"
                );
            }
        }
    }
    // The small tiles have half the rows a tile: more workgroups than the standard ones.
    let (s, l) = (plain[&(TileSet::Standard, 5)], plain[&(TileSet::Small, 5)]);
    assert!(
        l.workgroups_per_pass > s.workgroups_per_pass,
        "{l:?} vs {s:?}"
    );
    assert_eq!(l.dispatches_per_pass, s.dispatches_per_pass);
}

#[test]
fn split_k_raises_the_workgroups_of_the_224_plans() {
    // The occupancy the split buys at 224² (plans only: nothing runs), batch 1 and 64, for
    // a card wanting 264 workgroups: no GEMM dispatch gets fewer workgroups than unsplit,
    // every 3×3 conv at batch 1 gets at least 100 (7 or 25 tiles before), and at batch 64
    // (passes of 32 on lavapipe's 128 MiB bindings, 64 elsewhere) the block-1 3×3 convs
    // (784+ tiles) are not split.
    let Some(ctx) = common::gpu() else { return };
    let p = Params::seeded(5, 224, HeadSpec::default()).unwrap();
    let f = Folded::new(&p);
    let net = |target| {
        GpuNet::with_options(
            ctx.clone(),
            &f,
            GpuNetOptions {
                tiles: Some(TileSet::Standard),
                target_workgroups: Some(target),
                ..GpuNetOptions::default()
            },
        )
        .unwrap()
    };
    let (mut plain, mut split) = (net(1), net(264));
    for batch in [1, 64] {
        let (a, b) = (plain.plan_stats(batch), split.plan_stats(batch));
        eprintln!("224² batch {batch}: unsplit {a:?}\n               split   {b:?}");
        let gemms = |d: Vec<(rsnet::gpu::kernel::KernelKey, u64)>| -> Vec<u64> {
            d.into_iter()
                .filter(|(k, _)| k.is(&rsnet::gpu::net_kernels::CONV))
                .map(|(_, g)| g)
                .collect()
        };
        let (ga, gb) = (
            gemms(plain.plan_dispatches(batch)),
            gemms(split.plan_dispatches(batch)),
        );
        assert_eq!(ga.len(), gb.len());
        eprintln!("  GEMM workgroups unsplit {ga:?}\n  GEMM workgroups split   {gb:?}");
        assert!(ga.iter().zip(&gb).all(|(a, b)| b >= a), "{ga:?} vs {gb:?}");
        // The dense layers' conv2 (3×3) among the GEMMs: after the stem, block 1's
        // (conv1, conv2) pairs at 1.., the transition at 13, block 2's pairs at 14...
        let conv2: Vec<usize> = (0..6)
            .map(|i| 2 + 2 * i)
            .chain((0..12).map(|i| 15 + 2 * i))
            .collect();
        if batch == 1 {
            assert!(conv2.iter().all(|&i| gb[i] >= 100), "{gb:?}");
            assert!(conv2.iter().all(|&i| ga[i] <= 25), "{ga:?}");
            assert!(b.dispatches_per_pass > a.dispatches_per_pass);
        } else {
            assert!(conv2[..6].iter().all(|&i| gb[i] == ga[i]), "{gb:?}");
        }
    }
}

#[test]
fn a_memory_budget_splits_the_batch_and_changes_no_output() {
    // A budget of the weights plus 2.5 patches' buffers: 2 patches a pass, so batch 5 runs
    // as 2 + 2 + 1 (the last on the same plan), and equals the one-pass run and the CPU.
    let Some(ctx) = common::gpu() else { return };
    let p = Params::seeded(31, 64, HEADS).unwrap();
    let f = Folded::new(&p);
    let x = input(5, 64, 8);
    let mut whole = GpuNet::with_options(
        ctx.clone(),
        &f,
        GpuNetOptions {
            memory_budget: Some(u64::MAX),
            ..GpuNetOptions::default()
        },
    )
    .unwrap();
    let one = whole.forward(&x, 5).unwrap();
    assert_eq!(whole.last_stats().passes, 1);
    let b = whole.pass_bytes();
    eprintln!("64² pass: {b:?}");
    let budget = b.fixed + 5 * b.total_per_patch / 2;
    let mut small = GpuNet::with_options(
        ctx.clone(),
        &f,
        GpuNetOptions {
            memory_budget: Some(budget),
            ..GpuNetOptions::default()
        },
    )
    .unwrap();
    assert_eq!(small.max_chunk(), 2, "budget {budget}");
    let split = small.forward(&x, 5).unwrap();
    assert_eq!(small.last_stats().passes, 3);
    // The GEMV path (2 rows a pass) against the GEMM path (5 rows): float rounding only.
    let (e, m) = max_err(&split.spectrum, &one.spectrum);
    eprintln!("budget-capped vs one pass: spectrum max err {e:.3e} of {m:.4}");
    assert!(e <= 1e-5 * m, "{e}");
    let (e, _) = max_err(
        split.terrain_probs.as_ref().unwrap(),
        one.terrain_probs.as_ref().unwrap(),
    );
    assert!(e <= 1e-5, "{e}");
    assert_eq!(
        split.xf_stats, one.xf_stats,
        "the backbone does not depend on the chunk"
    );
    let c = CpuNet::new(&f).forward(&mut Workspace::default(), &x, 5, None);
    compare("budget-capped", &split, &c);

    // Less than the weights and one patch: a typed error naming the budget, not a crash.
    let err = GpuNet::with_options(
        ctx,
        &f,
        GpuNetOptions {
            memory_budget: Some(b.fixed + b.total_per_patch - 1),
            ..GpuNetOptions::default()
        },
    )
    .err()
    .expect("the budget cannot hold one patch");
    eprintln!("too small a budget: {err}");
    assert_eq!(err.kind, rsnet::gpu::FailureKind::OutOfMemory);
    assert!(err.to_string().contains("budget"), "{err}");
}

#[test]
fn pytorch_golden_at_64_on_gpu() {
    let Some(ctx) = common::gpu() else { return };
    let bytes = common::golden_bytes("golden_64.safetensors");
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let t = |n: &str| bytemuck::pod_collect_to_vec::<u8, f32>(st.tensor(n).unwrap().data());
    let p = Params::seeded(1234, 64, HEADS).unwrap();
    let mut gpu = GpuNet::new(ctx, &Folded::new(&p)).unwrap();
    let out = gpu.forward(&t("input"), 2).unwrap();
    let (e, m) = max_err(&out.spectrum, &t("spectrum"));
    eprintln!("golden 64: spectrum err {e:.3e} of {m:.4}");
    assert!(e <= 1e-3 * m);
    let (e, _) = max_err(out.terrain_probs.as_ref().unwrap(), &t("terrain_probs"));
    assert!(e <= 1e-3, "terrain {e}");
    let (e, m) = max_err(out.friction.as_ref().unwrap(), &t("friction"));
    assert!(e <= 1e-3 * m.max(1e-3), "friction {e}");
}

#[test]
fn weights_files_in_f16_and_f32_run_on_gpu() {
    let Some(ctx) = common::gpu() else { return };
    let dir = tempfile::tempdir().unwrap();
    let mut w = rsnet::weights::seeded(4321, 64).unwrap();
    w.params = Params::seeded(4321, 64, HEADS).unwrap();
    w.meta.labels = Some(
        ["asphalt", "grass", "sand", "tile"]
            .map(String::from)
            .to_vec(),
    );
    let x = input(3, 64, 5);
    for f16 in [false, true] {
        let path = dir.path().join(if f16 {
            "w16.safetensors"
        } else {
            "w32.safetensors"
        });
        rsnet::weights::save(&path, &w, f16).unwrap();
        let back = rsnet::weights::load(&path, None).unwrap();
        let f = Folded::new(&back.params);
        let c = CpuNet::new(&f).forward(&mut Workspace::default(), &x, 3, None);
        let g = GpuNet::new(ctx.clone(), &f)
            .unwrap()
            .forward(&x, 3)
            .unwrap();
        compare(if f16 { "f16 file" } else { "f32 file" }, &g, &c);
    }
}
