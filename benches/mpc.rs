//! Criterion benchmark of one quadruped MPC cycle on the trot example problem (horizon 10,
//! 60 force variables): building the condensed QP, and solving it with Clarabel, for the
//! exact cone and the pyramid (`rsnet bench mpc` prints the same figures as JSON).
use criterion::{criterion_group, criterion_main, Criterion};
use rsnet::quadruped::model::Robot;
use rsnet::quadruped::mpc::{Cone, ExampleProblem, Mpc, MpcConfig};

fn mpc(c: &mut Criterion) {
    let robot = Robot::go1();
    let ex = ExampleProblem::trot(&robot, 10);
    for cone in [Cone::Exact, Cone::Pyramid] {
        let mut cfg = MpcConfig::paper();
        cfg.cone = cone;
        let mpc = Mpc::new(robot.clone(), cfg.clone());
        let problem = ex.problem(0.5);
        c.bench_function(&format!("mpc_build_{}", cone.name()), |b| {
            b.iter(|| mpc.build(&problem).expect("build"))
        });
        let qp = mpc.build(&problem).expect("build");
        c.bench_function(&format!("mpc_solve_{}", cone.name()), |b| {
            b.iter(|| qp.solve(cfg.fast_solver).expect("solve"))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(3));
    targets = mpc
}
criterion_main!(benches);
