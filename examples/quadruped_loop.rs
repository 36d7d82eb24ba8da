//! What a legged robot's control loop does with the library each cycle: hand the MPC the
//! body state, where the feet are, which feet will be in stance over the horizon and the
//! ground's μ (here from the network on a patch of the ground ahead), and apply the first
//! step's forces. The robot here is the project's simulator; on hardware the state comes from
//! the estimator and the forces go to the legs as τ = Jᵀ(−f).
//!
//! ```text
//! cargo run --release --example quadruped_loop -- [PATCH.png] [MU_TRUE]
//! ```
//! Without arguments μ̂ comes from a patch of the test subset's asphalt, and the ground's true
//! μ is 0.74.

use rsnet::engine::{BackendChoice, Engine};
use rsnet::quadruped::controller::{Controller, ControllerConfig};
use rsnet::quadruped::model::Robot;
use rsnet::quadruped::sim::{Sim, SimParams};

fn main() -> Result<(), rsnet::Error> {
    let mut args = std::env::args().skip(1);
    let patch = args
        .next()
        .unwrap_or_else(|| "data/test_subset/img/asphalt_0014.png".into());
    let mu_true: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0.74);

    // Perception, once per camera frame: μ̂ of the ground ahead.
    let mut engine = Engine::new(rsnet::weights::load_default()?, BackendChoice::Cpu)?;
    let out = engine.run_images(&[rsnet::preprocess::load_image(patch.as_ref())?])?;
    let mu_hat = out.friction(0).unwrap_or(0.5) as f64;
    println!("μ̂ = {mu_hat:.3} from {patch} (true μ {mu_true})");

    // Control, every millisecond.
    let robot = Robot::go1();
    let mut sim = Sim::standing(robot.clone(), SimParams::new(mu_true), robot.stand_height);
    let mut ctl = Controller::new(robot, ControllerConfig::paper());
    let mut solve_ms = Vec::new();
    while sim.t < 3.0 {
        let state = sim.body_state();
        let (legs, solution) = ctl.update(sim.t, &state, &sim.foot_positions(), mu_hat);
        if let Some(s) = solution {
            solve_ms.push(s.build_ms + s.solve_ms);
            if s.fallback {
                eprintln!(
                    "t = {:.3} s: MPC failed ({:?}), using the previous plan",
                    sim.t, s.status
                );
            }
        }
        sim.step(&legs);
        if ((sim.t * 1000.0).round() as usize).is_multiple_of(500) {
            let s = sim.body_state();
            println!(
                "t = {:.1} s  CoM height {:.3} m  forward velocity {:.2} m/s",
                sim.t, s.pos.z, s.vel.x
            );
        }
    }
    solve_ms.sort_by(f64::total_cmp);
    println!(
        "{} MPC solves, median {:.3} ms",
        solve_ms.len(),
        solve_ms[solve_ms.len() / 2]
    );
    Ok(())
}
