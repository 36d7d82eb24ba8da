//! The friction-cone MPC: solutions lie in the cone at μ = 1.0 and μ = 0.05, the exact
//! discretisation matches the closed form, and a failed solve falls back without panicking.

use nalgebra::Vector3;
use rsnet::quadruped::model::{BodyState, Robot, GRAVITY};
use rsnet::quadruped::mpc::{
    discretise, Cone, ExampleProblem, Mpc, MpcConfig, MpcProblem, Reference, SolveStatus,
};

fn check_forces(
    sol: &[[Vector3<f64>; 4]],
    contacts: &[[bool; 4]],
    mu: f64,
    cone: Cone,
    f_max: f64,
) {
    for (k, step) in sol.iter().enumerate() {
        for leg in 0..4 {
            let f = step[leg];
            if !contacts[k][leg] {
                assert_eq!(
                    f,
                    Vector3::zeros(),
                    "swing foot {leg} at step {k} has a force"
                );
                continue;
            }
            // Solver tolerance: 1e-8 relative in units of body weight.
            let tol = 1e-5;
            assert!(f.z >= -tol && f.z <= f_max + tol, "fz {} at step {k}", f.z);
            match cone {
                Cone::Exact => assert!(
                    f.xy().norm() <= mu * f.z + tol,
                    "step {k} leg {leg}: |f_t| {} > mu fz {}",
                    f.xy().norm(),
                    mu * f.z
                ),
                Cone::Pyramid => assert!(
                    f.x.abs() <= mu * f.z + tol && f.y.abs() <= mu * f.z + tol,
                    "step {k} leg {leg}: {f:?} outside the pyramid"
                ),
            }
        }
    }
}

#[test]
fn solves_lie_in_the_cone_at_mu_one_and_low_mu() {
    let robot = Robot::go1();
    for cone in [Cone::Exact, Cone::Pyramid] {
        for mu in [1.0, 0.5, 0.05] {
            let mut cfg = MpcConfig::paper();
            cfg.cone = cone;
            let ex = ExampleProblem::trot(&robot, cfg.horizon);
            let mut mpc = Mpc::new(robot.clone(), cfg);
            let sol = mpc.solve(&ex.problem(mu));
            assert_eq!(sol.status, SolveStatus::Solved, "{cone:?} mu {mu}");
            assert!(!sol.fallback);
            check_forces(&sol.forces, &ex.contacts, mu, cone, robot.f_max);
            // The stance pair carries about the weight (it is asked to keep its height).
            let fz: f64 = sol.forces[0].iter().map(|f| f.z).sum();
            let w = robot.mass * GRAVITY;
            assert!(
                fz > 0.6 * w && fz < 1.6 * w,
                "{cone:?} mu {mu}: sum fz {fz} vs weight {w}"
            );
        }
    }
}

#[test]
fn low_friction_binds_the_cone_and_high_friction_does_not() {
    // Asked to accelerate from rest to 0.5 m/s, the MPC wants more tangential force than
    // μ = 0.05 allows: the cone binds (|f_t| = μ fz). With μ = 1 it does not.
    let robot = Robot::go1();
    let state = BodyState {
        rpy: Vector3::zeros(),
        pos: Vector3::new(0.0, 0.0, 0.32),
        omega: Vector3::zeros(),
        vel: Vector3::zeros(),
    };
    let feet = robot
        .stance_feet_body()
        .map(|f| Vector3::new(f.x, f.y, 0.0));
    let contacts = [[true; 4]; 10];
    let mut ratios = Vec::new();
    for mu in [0.05, 1.0] {
        let mut mpc = Mpc::new(robot.clone(), MpcConfig::paper());
        let sol = mpc.solve(&MpcProblem {
            state,
            feet,
            contacts: &contacts,
            mu,
            reference: Reference::paper(),
        });
        assert_eq!(sol.status, SolveStatus::Solved);
        let f = sol.forces[0][0];
        ratios.push(f.xy().norm() / f.z);
    }
    assert!(
        (ratios[0] - 0.05).abs() < 1e-4,
        "mu 0.05: ratio {}",
        ratios[0]
    );
    assert!(
        ratios[1] < 0.9 && ratios[1] > 0.05,
        "mu 1: ratio {}",
        ratios[1]
    );
}

#[test]
fn standing_low_pushes_up_more_than_the_weight() {
    let robot = Robot::go1();
    let mut state = BodyState {
        rpy: Vector3::zeros(),
        pos: Vector3::new(0.0, 0.0, 0.30),
        omega: Vector3::zeros(),
        vel: Vector3::zeros(),
    };
    let feet = robot
        .stance_feet_body()
        .map(|f| Vector3::new(f.x, f.y, 0.0));
    let contacts = [[true; 4]; 10];
    let still = Reference {
        height: 0.32,
        vel_x: 0.0,
        vel_y: 0.0,
        yaw_rate: 0.0,
    };
    let mut mpc = Mpc::new(robot.clone(), MpcConfig::paper());
    let low = mpc.solve(&MpcProblem {
        state,
        feet,
        contacts: &contacts,
        mu: 0.6,
        reference: still,
    });
    state.pos.z = 0.34;
    let high = mpc.solve(&MpcProblem {
        state,
        feet,
        contacts: &contacts,
        mu: 0.6,
        reference: still,
    });
    let w = robot.mass * GRAVITY;
    let sum = |s: &rsnet::quadruped::mpc::MpcSolution| s.forces[0].iter().map(|f| f.z).sum::<f64>();
    assert!(sum(&low) > w, "2 cm low: {} <= weight {w}", sum(&low));
    assert!(sum(&high) < w, "2 cm high: {} >= weight {w}", sum(&high));
    // Symmetric stance and task: four equal normal forces, no tangential force.
    for f in &low.forces[0] {
        assert!(
            (f.z - low.forces[0][0].z).abs() < 1e-3 * w && f.xy().norm() < 1e-3 * w,
            "{f:?}"
        );
    }
}

#[test]
fn discretisation_matches_the_closed_form_of_a_constant_force() {
    // For a constant force f on a body at rest: v(dt) = (f/m − g)·dt, p(dt) = ½(f/m − g)·dt².
    let robot = Robot::go1();
    let state = BodyState {
        rpy: Vector3::new(0.0, 0.0, 0.3),
        pos: Vector3::new(0.1, 0.0, 0.3),
        omega: Vector3::zeros(),
        vel: Vector3::zeros(),
    };
    let feet = robot.stance_feet_body().map(|f| f + state.pos);
    let dt = 0.05;
    let (ad, bd) = discretise(&robot, &state, &feet, dt);
    let m = robot.mass;
    for i in 0..3 {
        for leg in 0..4 {
            let c = 3 * leg + i;
            assert!((bd[(9 + i, c)] - dt / m).abs() < 1e-12, "v row {i}");
            assert!(
                (bd[(3 + i, c)] - 0.5 * dt * dt / m).abs() < 1e-12,
                "p row {i}"
            );
        }
    }
    // Gravity through the 13th state.
    assert!((ad[(11, 12)] + dt).abs() < 1e-12);
    assert!((ad[(5, 12)] + 0.5 * dt * dt).abs() < 1e-12);
    // Semigroup property of an exact discretisation: A(dt) = A(dt/2)².
    let (ah, _) = discretise(&robot, &state, &feet, dt / 2.0);
    assert!((ah * ah - ad).abs().max() < 1e-12);
}

#[test]
fn failed_solves_fall_back_to_the_previous_plan_without_panicking() {
    let robot = Robot::go1();
    let ex = ExampleProblem::trot(&robot, 10);
    let mut mpc = Mpc::new(robot.clone(), MpcConfig::paper());
    let good = mpc.solve(&ex.problem(0.5));
    assert_eq!(good.status, SolveStatus::Solved);
    for bad_mu in [f64::NAN, -0.1, 0.0] {
        let sol = mpc.solve(&ex.problem(bad_mu));
        assert!(matches!(sol.status, SolveStatus::Failed(_)), "mu {bad_mu}");
        assert!(sol.fallback);
        assert_eq!(sol.forces.len(), 10);
    }
    // The first fallback is the good plan's next step (for feet in stance now).
    let mut mpc = Mpc::new(robot.clone(), MpcConfig::paper());
    let good = mpc.solve(&ex.problem(0.5));
    let fb = mpc.solve(&ex.problem(f64::NAN));
    for leg in 0..4 {
        let want = if ex.contacts[0][leg] {
            good.forces[1][leg]
        } else {
            Vector3::zeros()
        };
        assert_eq!(fb.forces[0][leg], want, "leg {leg}");
    }
    // No stance foot anywhere, a non-finite state: reported, not panicking.
    let air = [[false; 4]; 10];
    let sol = mpc.solve(&MpcProblem {
        contacts: &air,
        ..ex.problem(0.5)
    });
    assert!(matches!(sol.status, SolveStatus::Failed(_)));
    let mut nan = ex.problem(0.5);
    nan.state.vel.x = f64::INFINITY;
    assert!(matches!(mpc.solve(&nan).status, SolveStatus::Failed(_)));
    // With no previous plan the fallback shares the weight between the stance feet.
    let mut fresh = Mpc::new(robot.clone(), MpcConfig::paper());
    let fb = fresh.solve(&ex.problem(f64::NAN));
    let fz: f64 = fb.forces[0].iter().map(|f| f.z).sum();
    assert!((fz - robot.mass * GRAVITY).abs() < 1e-9);
}

#[test]
fn per_foot_friction_binds_each_foot_at_its_own_cone() {
    // Accelerating from rest: with μ = 0.05 under the front feet and 1.0 under the rear,
    // the front feet's forces sit on their 0.05 cone while the rear ones push harder than
    // 0.05 allows. The same μ on all four gives the single-μ solve's forces.
    let robot = Robot::go1();
    let state = BodyState {
        rpy: Vector3::zeros(),
        pos: Vector3::new(0.0, 0.0, 0.32),
        omega: Vector3::zeros(),
        vel: Vector3::zeros(),
    };
    let feet = robot
        .stance_feet_body()
        .map(|f| Vector3::new(f.x, f.y, 0.0));
    let contacts = [[true; 4]; 10];
    let problem = MpcProblem {
        state,
        feet,
        contacts: &contacts,
        mu: 0.3,
        reference: Reference::paper(),
    };
    let mu = [0.05, 0.05, 1.0, 1.0];
    let mut mpc = Mpc::new(robot.clone(), MpcConfig::paper());
    let sol = mpc.solve_per_foot(&problem, &mu);
    assert_eq!(sol.status, SolveStatus::Solved);
    for (k, step) in sol.forces.iter().enumerate() {
        for leg in 0..4 {
            let f = step[leg];
            assert!(
                f.xy().norm() <= mu[leg] * f.z + 1e-5,
                "step {k} leg {leg}: |f_t| {} > mu fz {}",
                f.xy().norm(),
                mu[leg] * f.z
            );
        }
    }
    let ratio = |f: Vector3<f64>| f.xy().norm() / f.z;
    let r: Vec<f64> = (0..4).map(|l| ratio(sol.forces[0][l])).collect();
    assert!(
        r[0] <= 0.05 + 1e-4 && r[1] <= 0.05 + 1e-4,
        "front ratios {r:?}"
    );
    assert!(r[2] > 0.1 && r[3] > 0.1, "rear ratios {r:?}");
    let same = Mpc::new(robot.clone(), MpcConfig::paper()).solve_per_foot(&problem, &[0.3; 4]);
    let single = Mpc::new(robot, MpcConfig::paper()).solve(&problem);
    for leg in 0..4 {
        assert!((same.forces[0][leg] - single.forces[0][leg]).norm() < 1e-9);
    }
    // A bad μ on one foot fails the solve (and falls back) instead of panicking.
    let bad = mpc.solve_per_foot(&problem, &[0.5, f64::NAN, 0.5, 0.5]);
    assert!(bad.fallback);
}
