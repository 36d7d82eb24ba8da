//! `rsnet quadruped run`, `rsnet quadruped-mc` and `rsnet bench mpc` as a user runs them,
//! and bad inputs (clear message, non-zero exit, never a panic).

mod common;

use common::rsnet_status as run;

fn last_json(out: &str) -> serde_json::Value {
    serde_json::from_str(out.lines().last().expect("output")).expect("last line is JSON")
}

#[test]
fn run_json_reports_the_fall_on_ice_and_the_oracle_walking() {
    let (rc, out, err) = run(&[
        "quadruped",
        "run",
        "--terrain",
        "oiled_plate",
        "--controller",
        "fixed",
        "--duration",
        "2",
        "--json",
    ]);
    assert_eq!(rc, 0, "{err}");
    let v = last_json(&out);
    for k in [
        "success",
        "fell_at_s",
        "min_com_height_m",
        "mean_forward_velocity_mps",
        "mu_true",
        "mu_used",
        "slippage_ratio",
        "tracking_cost",
        "effort_cost",
        "solves",
        "solver_failures",
        "solve_ms_median",
        "solve_ms_p99",
        "max_cone_violation",
    ] {
        assert!(v.get(k).is_some(), "missing {k} in {v}");
    }
    assert_eq!(v["success"], false);
    assert!(v["fell_at_s"].as_f64().unwrap() < 2.0);
    assert_eq!(v["mu_true"], 0.05);
    assert_eq!(v["mu_used"], 0.5);

    let (rc, out, err) = run(&[
        "quadruped",
        "run",
        "--mu-true",
        "0.05",
        "--controller",
        "oracle",
        "--duration",
        "2",
        "--json",
        "--cone",
        "pyramid",
    ]);
    assert_eq!(rc, 0, "{err}");
    let v = last_json(&out);
    assert_eq!(v["success"], true);
    assert!(v["fell_at_s"].is_null());
    assert_eq!(v["cone"], "pyramid");
    assert!(v["min_com_height_m"].as_f64().unwrap() > 0.25);
}

#[test]
fn run_estimated_uses_the_network_on_a_patch_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("ep.png");
    let (rc, out, err) = run(&[
        "quadruped",
        "run",
        "--terrain",
        "asphalt",
        "--duration",
        "1",
        "--json",
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert_eq!(rc, 0, "{err}");
    let v = last_json(&out);
    let mu_hat = v["mu_hat"].as_f64().expect("mu_hat");
    assert!((0.05..=1.0).contains(&mu_hat));
    assert_eq!(v["mu_used"].as_f64().unwrap(), mu_hat);
    assert!(v["images"][0].as_str().unwrap().contains("asphalt"));
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1000, 900));
}

#[test]
fn monte_carlo_json_has_the_table_and_shows_the_fixed_controller_failing_on_ice() {
    let dir = tempfile::tempdir().unwrap();
    let (rc, out, err) = run(&[
        "quadruped-mc",
        "--episodes",
        "6",
        "--terrain",
        "asphalt,oiled_plate",
        "--duration",
        "1.5",
        "--seed",
        "3",
        "--json",
        "--plot",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(rc, 0, "{err}");
    let v = last_json(&out);
    assert_eq!(v["episodes"], 6);
    for c in ["fixed", "estimated", "oracle"] {
        for k in [
            "success_rate",
            "slippage_ratio",
            "tracking_cost",
            "effort_cost",
        ] {
            assert!(v[c][k].is_number(), "{c}.{k} in {v}");
        }
    }
    assert_eq!(v["oracle"]["tracking_cost"], 1.0);
    let classes = v["classes"].as_array().unwrap();
    let ice = classes
        .iter()
        .find(|c| c["class"] == "oiled_plate")
        .expect("oiled_plate drawn");
    assert_eq!(ice["fixed"], 0.0);
    assert_eq!(ice["oracle"], 1.0);
    assert!(
        ice["estimated"].is_null(),
        "no patch of oiled_plate in the test subset"
    );
    assert!(dir.path().join("com_height_low_friction.png").is_file());
    assert!(dir.path().join("success_by_class.png").is_file());
}

#[test]
fn bench_mpc_prints_json_last() {
    let (rc, out, err) = run(&["bench", "mpc", "--iters", "5", "--cone", "pyramid"]);
    assert_eq!(rc, 0, "{err}");
    let v = last_json(&out);
    assert_eq!(v["what"], "mpc");
    assert_eq!(v["cone"], "pyramid");
    assert_eq!(v["variables"], 60);
    for k in ["median_ms", "p99_ms", "build_ms"] {
        assert!(v[k].as_f64().unwrap() > 0.0, "{k}");
    }
}

#[test]
fn bad_inputs_are_clear_errors() {
    let cases: [(&[&str], &str); 7] = [
        (
            &[
                "quadruped",
                "run",
                "--mu-true",
                "-1",
                "--controller",
                "oracle",
            ],
            "--mu-true",
        ),
        (
            &[
                "quadruped",
                "run",
                "--terrain",
                "lava",
                "--controller",
                "fixed",
            ],
            "--terrain \"lava\"",
        ),
        (
            &["quadruped", "run", "--controller", "fixed"],
            "--terrain CLASS or --mu-true",
        ),
        (
            &["quadruped", "run", "--terrain", "ice"],
            "no patch of class \"ice\"",
        ),
        (
            &[
                "quadruped",
                "run",
                "--mu-true",
                "0.5",
                "--controller",
                "oracle",
                "--duration",
                "0",
            ],
            "--duration",
        ),
        (
            &["quadruped-mc", "--data", "/nonexistent", "--episodes", "2"],
            "index.csv",
        ),
        (
            &["quadruped-mc", "--terrain", "lava", "--episodes", "2"],
            "built-in table",
        ),
    ];
    for (args, want) in cases {
        let (rc, _, err) = run(args);
        assert_eq!(rc, 1, "{args:?}: {err}");
        assert!(
            err.contains("rsnet: error:") && err.contains(want),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn mc_walks_on_mu_lo_when_asked_and_it_is_below_mu_hat() {
    // The same episodes with μ̂ and with μ_lo: every class's mean estimate with μ_lo is at
    // most μ̂'s (μ_lo = max(0, μ̂ − m) ≥ clamped to the MPC's range), and the JSON says which.
    let mc = |which: &str| {
        let (rc, out, err) = run(&[
            "quadruped-mc",
            "--episodes",
            "12",
            "--terrain",
            "asphalt,slick_plate,sand",
            "--duration",
            "0.5",
            "--seed",
            "5",
            "--mu-estimate",
            which,
            "--json",
        ]);
        assert_eq!(rc, 0, "{err}");
        assert!(
            err.contains(if which == "lo" { "μ_lo" } else { "μ̂" }),
            "{err}"
        );
        last_json(&out)
    };
    let (hat, lo) = (mc("hat"), mc("lo"));
    assert_eq!(hat["mu_estimate"], "hat");
    assert_eq!(lo["mu_estimate"], "lo");
    let means = |v: &serde_json::Value| -> Vec<(String, f64)> {
        v["classes"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|c| Some((c["class"].as_str()?.to_string(), c["mu_hat_mean"].as_f64()?)))
            .collect()
    };
    let (h, l) = (means(&hat), means(&lo));
    assert_eq!(h.len(), 3, "{hat}");
    let mut lower = 0;
    for ((ch, mh), (cl, ml)) in h.iter().zip(&l) {
        assert_eq!(ch, cl);
        assert!(ml <= &(mh + 1e-9), "{ch}: μ_lo mean {ml} above μ̂ mean {mh}");
        lower += usize::from(*ml < mh - 1e-3);
    }
    assert!(lower >= 1, "μ_lo equals μ̂ everywhere: {h:?} {l:?}");
}
