//! The simulator's physics, and the controller walking in it: free fall at g, momentum
//! conserved without contact, standing stays up, commanded forces in the cone, and the
//! paper's failure: on μ = 0.05 a controller assuming 0.5 slips and falls, the oracle walks.

use nalgebra::Vector3;
use rsnet::quadruped::episode::{run_episode, EpisodeConfig};
use rsnet::quadruped::gait::Gait;
use rsnet::quadruped::model::Robot;
use rsnet::quadruped::mpc::{Cone, Reference};
use rsnet::quadruped::sim::{LegCommand, Sim, SimParams};

fn lifted(gravity: f64, height: f64) -> Sim {
    let mut p = SimParams::new(1.0);
    p.gravity = gravity;
    let mut sim = Sim::standing(Robot::go1(), p, 0.32);
    let lift = Vector3::new(0.0, 0.0, height);
    sim.body.pos += lift;
    for f in sim.feet.iter_mut() {
        f.pos += lift;
    }
    sim
}

#[test]
fn without_contact_the_body_falls_at_g() {
    let mut sim = lifted(9.81, 2.0);
    let z0 = sim.body.pos.z;
    let steps = 500;
    for _ in 0..steps {
        sim.step(&[LegCommand::Limp; 4]);
    }
    let t = steps as f64 * sim.params().dt;
    let z = z0 - 0.5 * 9.81 * t * t;
    assert!(
        (sim.body.pos.z - z).abs() < 2e-3,
        "z {} vs {z}",
        sim.body.pos.z
    );
    assert!(
        (sim.body.vel.z + 9.81 * t).abs() < 1e-9,
        "vz {}",
        sim.body.vel.z
    );
    for f in &sim.feet {
        assert!((f.vel.z + 9.81 * t).abs() < 1e-9 && f.ground_force == Vector3::zeros());
    }
}

#[test]
fn without_contact_or_gravity_momentum_is_conserved() {
    let mut sim = lifted(0.0, 1.0);
    sim.body.vel = Vector3::new(0.3, -0.1, 0.2);
    sim.body.ang_mom = Vector3::new(0.05, 0.2, -0.1);
    let (p0, l0) = sim.momentum();
    // The legs swing their feet about (internal forces only).
    for i in 0..2000 {
        let t = i as f64 * 1e-3;
        let cmds = std::array::from_fn(|leg| {
            let pos =
                sim.shoulder(leg) + Vector3::new(0.1 * (7.0 * t + leg as f64).sin(), 0.0, -0.25);
            LegCommand::Swing {
                pos,
                vel: Vector3::zeros(),
            }
        });
        sim.step(&cmds);
    }
    let (p1, l1) = sim.momentum();
    assert!((p1 - p0).norm() < 1e-9, "linear momentum {p0} -> {p1}");
    assert!(
        (l1 - l0).norm() < 2e-3 * l0.norm().max(1.0),
        "angular momentum {l0} -> {l1}"
    );
    // The body did move relative to its feet (the test is not vacuous).
    assert!((sim.feet[0].pos - sim.shoulder(0)).norm() > 0.2);
}

#[test]
fn standing_on_high_friction_stays_up() {
    let mut cfg = EpisodeConfig::paper(1.0, 1.0);
    cfg.controller.gait = Gait::stand();
    cfg.controller.reference = Reference {
        height: 0.32,
        vel_x: 0.0,
        vel_y: 0.0,
        yaw_rate: 0.0,
    };
    cfg.duration_s = 3.0;
    let r = run_episode(&cfg);
    assert!(r.success, "{r:?}");
    assert!(r.min_com_height_m > 0.3, "{}", r.min_com_height_m);
    assert!(r.mean_forward_velocity_mps.abs() < 0.02);
    assert_eq!(r.solver_failures, 0);
}

#[test]
fn every_commanded_stance_force_lies_in_the_cone() {
    for (mu, cone) in [
        (0.6, Cone::Exact),
        (0.05, Cone::Exact),
        (1.0, Cone::Exact),
        (0.3, Cone::Pyramid),
    ] {
        let mut cfg = EpisodeConfig::paper(mu, mu);
        cfg.cone = cone;
        cfg.duration_s = 2.0;
        let r = run_episode(&cfg);
        assert!(
            r.success && r.solves > 50 && r.solver_failures == 0,
            "mu {mu}: {r:?}"
        );
        match cone {
            Cone::Exact => assert!(
                r.max_cone_violation < 1e-3,
                "mu {mu}: {}",
                r.max_cone_violation
            ),
            // The pyramid's corners are √2·μ: outside the exact cone by at most (√2 − 1)·μ·fz.
            Cone::Pyramid => assert!(r.max_cone_violation < (2f64.sqrt() - 1.0) * mu * 150.0),
        }
    }
}

#[test]
fn on_ice_assuming_mu_half_slips_and_falls_while_the_true_mu_walks() {
    let mut fixed = EpisodeConfig::paper(0.05, 0.5);
    fixed.duration_s = 4.0;
    fixed.record_trace = true;
    let f = run_episode(&fixed);
    assert!(!f.success && f.fell_at_s.is_some(), "{f:?}");
    assert!(
        f.slip_fraction > 0.5,
        "feet slid in {} of contacts",
        f.slip_fraction
    );
    // The ground gives at most μ_true: the tangential/normal ratio reaches it and no more.
    let tr = f.trace.as_ref().unwrap();
    let max = tr
        .slip_ratio
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    assert!(
        max > 0.05 * 0.98 && max <= 0.05 + 1e-9,
        "max slip ratio {max}"
    );

    let mut oracle = EpisodeConfig::paper(0.05, 0.05);
    oracle.duration_s = 4.0;
    let o = run_episode(&oracle);
    assert!(o.success, "{o:?}");
    assert!(o.min_com_height_m > 0.28);
    assert!(
        o.mean_forward_velocity_mps > 0.3,
        "{}",
        o.mean_forward_velocity_mps
    );
    assert!(o.slippage_ratio <= 0.05 + 1e-9);
}

#[test]
fn walking_on_good_ground_tracks_the_task_and_is_deterministic() {
    let mut cfg = EpisodeConfig::paper(0.7, 0.7);
    cfg.duration_s = 3.0;
    cfg.seed = 5;
    let a = run_episode(&cfg);
    let b = run_episode(&cfg);
    assert!(a.success);
    assert!(
        (a.mean_forward_velocity_mps - 0.5).abs() < 0.1,
        "{}",
        a.mean_forward_velocity_mps
    );
    assert!(a.min_com_height_m > 0.28);
    assert_eq!(a.min_com_height_m, b.min_com_height_m);
    assert_eq!(a.tracking_cost, b.tracking_cost);
    cfg.seed = 6;
    assert_ne!(run_episode(&cfg).tracking_cost, a.tracking_cost);
}
