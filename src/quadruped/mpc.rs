//! Convex (linear) MPC of the ground reaction forces, in the style of MIT Cheetah 3's: the
//! body is one rigid body with 13 states [roll, pitch, yaw, p, ω, v, g]; the model is
//! linearised about the current yaw and feet, discretised exactly (matrix exponential), and
//! condensed into a QP over the stance feet's forces only (swing feet have no variables).
//! The friction constraint is the exact cone √(fx² + fy²) ≤ μ·fz (a second-order cone) or
//! the pyramid |fx|, |fy| ≤ μ·fz; 0 ≤ fz ≤ f_max. The QP is solved with Clarabel.
//!
//! A solve that fails (infeasible, numerical trouble, a bad μ) never panics: it is reported
//! in [`MpcSolution::status`] and the forces fall back to the previous plan's next step.

use super::model::{BodyState, Robot, GRAVITY, PAPER_FORCE_WEIGHT};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, Vector3};
use std::time::Instant;

/// One force per foot (leg order), world frame, N.
pub type FootForces = [Vector3<f64>; 4];

/// The friction constraint's shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Cone {
    /// √(fx² + fy²) ≤ μ fz: a second-order cone per stance foot and step.
    #[default]
    Exact,
    /// |fx| ≤ μ fz and |fy| ≤ μ fz: four half-planes, lets √2·μ through on the diagonals.
    Pyramid,
}

impl Cone {
    /// "exact" or "pyramid".
    pub fn name(self) -> &'static str {
        match self {
            Cone::Exact => "exact",
            Cone::Pyramid => "pyramid",
        }
    }
}

/// MPC settings. [`MpcConfig::paper`] gives paper Table II.
#[derive(Clone, Debug)]
pub struct MpcConfig {
    /// Steps in the horizon.
    pub horizon: usize,
    /// Step length, s.
    pub dt: f64,
    /// Diagonal of Q, one weight per state (see [`super::model::STATE_NAMES`]).
    pub state_weights: [f64; 13],
    /// Weight on every force component (α in H = 2(BᵀQB + αI)).
    pub force_weight: f64,
    /// Friction constraint shape.
    pub cone: Cone,
    /// Clarabel's equilibration and iterative refinement off: about twice as fast on this
    /// problem, which is small and well scaled (forces are solved in units of body weight).
    pub fast_solver: bool,
}

impl MpcConfig {
    /// Horizon 10, dt 0.05 s, the weights of paper Table II, exact cone, fast solver settings.
    pub fn paper() -> MpcConfig {
        MpcConfig {
            horizon: 10,
            dt: 0.05,
            state_weights: super::model::paper_state_weights(),
            force_weight: PAPER_FORCE_WEIGHT,
            cone: Cone::Exact,
            fast_solver: true,
        }
    }
}

/// What the body should do: height and velocities in the heading (yaw) frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference {
    /// CoM height, m.
    pub height: f64,
    /// Forward velocity, m/s.
    pub vel_x: f64,
    /// Sideways velocity, m/s.
    pub vel_y: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
}

impl Reference {
    /// The paper's task: CoM at 0.32 m, 0.5 m/s forward.
    pub fn paper() -> Reference {
        Reference {
            height: 0.32,
            vel_x: 0.5,
            vel_y: 0.0,
            yaw_rate: 0.0,
        }
    }
}

/// One MPC problem: what a control loop hands over each cycle.
#[derive(Clone, Debug)]
pub struct MpcProblem<'a> {
    /// The body now.
    pub state: BodyState,
    /// Foot positions in the world frame, m (swing feet: where they will touch down).
    pub feet: [Vector3<f64>; 4],
    /// Contact schedule over the horizon: `contacts[k][leg]` is true when the foot is in
    /// stance during step k. Shorter than the horizon: the last entry repeats.
    pub contacts: &'a [[bool; 4]],
    /// Friction coefficient the cone uses.
    pub mu: f64,
    /// The task.
    pub reference: Reference,
}

/// Whether a solve succeeded.
#[derive(Clone, Debug, PartialEq)]
pub enum SolveStatus {
    /// Clarabel reported a solution (or one of reduced accuracy).
    Solved,
    /// No usable solution; the reason. The forces are the fallback's.
    Failed(String),
}

/// The forces of one solve (or of the fallback).
#[derive(Clone, Debug)]
pub struct MpcSolution {
    /// Ground reaction forces on the body, world frame, N: one set of four per horizon step
    /// (zero for feet in swing). Apply `forces[0]` now.
    pub forces: Vec<[Vector3<f64>; 4]>,
    /// Solved, or failed and why.
    pub status: SolveStatus,
    /// Whether `forces` came from the fallback (previous plan's next step).
    pub fallback: bool,
    /// Time spent building the condensed QP, ms.
    pub build_ms: f64,
    /// Time spent in Clarabel, ms.
    pub solve_ms: f64,
    /// Interior-point iterations.
    pub iterations: u32,
}

/// The condensed QP of one problem, ready for Clarabel: minimise ½uᵀPu + qᵀu subject to
/// Au + s = b, s in the cones. u is the stance forces in units of `scale` newtons.
pub struct Qp {
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    /// (step, leg) of each 3-variable block.
    blocks: Vec<(usize, usize)>,
    horizon: usize,
    scale: f64,
}

impl Qp {
    /// Number of force variables (3 per stance foot and step).
    pub fn variables(&self) -> usize {
        self.q.len()
    }

    /// Solves with Clarabel. Returns the forces per step and the iteration count, or why not.
    pub fn solve(&self, fast: bool) -> Result<(Vec<FootForces>, u32), String> {
        let settings = DefaultSettings {
            verbose: false,
            equilibrate_enable: !fast,
            iterative_refinement_enable: !fast,
            ..DefaultSettings::default()
        };
        let mut solver =
            DefaultSolver::new(&self.p, &self.q, &self.a, &self.b, &self.cones, settings)
                .map_err(|e| format!("solver setup: {e:?}"))?;
        solver.solve();
        let sol = &solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            s => return Err(format!("solver status {s:?}")),
        }
        if sol.x.iter().any(|v| !v.is_finite()) {
            return Err("solver returned a non-finite force".into());
        }
        let mut forces = vec![[Vector3::zeros(); 4]; self.horizon];
        for (bi, &(k, leg)) in self.blocks.iter().enumerate() {
            forces[k][leg] =
                Vector3::new(sol.x[3 * bi], sol.x[3 * bi + 1], sol.x[3 * bi + 2]) * self.scale;
        }
        Ok((forces, sol.iterations))
    }
}

/// The continuous model's (A, B) discretised over `dt` with the matrix exponential of
/// [[A, B], [0, 0]]·dt: exact for a zero-order hold on the forces.
pub fn discretise(
    robot: &Robot,
    state: &BodyState,
    feet: &[Vector3<f64>; 4],
    dt: f64,
) -> (SMatrix<f64, 13, 13>, SMatrix<f64, 13, 12>) {
    let (s, c) = state.rpy.z.sin_cos();
    let rz = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
    // Euler-angle rates from ω with roll and pitch small: Θ̇ ≈ Rz(yaw)ᵀ ω.
    let i_world = rz * robot.inertia * rz.transpose();
    let i_inv = i_world.try_inverse().unwrap_or_else(Matrix3::identity);
    let mut m = DMatrix::<f64>::zeros(25, 25);
    m.view_mut((0, 6), (3, 3)).copy_from(&rz.transpose());
    m.view_mut((3, 9), (3, 3)).copy_from(&Matrix3::identity());
    // v̇z = −g with the 13th state holding g.
    m[(11, 12)] = -1.0;
    for (leg, f) in feet.iter().enumerate() {
        let r = f - state.pos;
        m.view_mut((6, 13 + 3 * leg), (3, 3))
            .copy_from(&(i_inv * r.cross_matrix()));
        m.view_mut((9, 13 + 3 * leg), (3, 3))
            .copy_from(&(Matrix3::identity() / robot.mass));
    }
    let e = (m * dt).exp();
    let ad: SMatrix<f64, 13, 13> = e.fixed_view::<13, 13>(0, 0).into_owned();
    let bd: SMatrix<f64, 13, 12> = e.fixed_view::<13, 12>(0, 13).into_owned();
    (ad, bd)
}

/// The reference trajectory x_ref(k+1) for k in 0..horizon, stacked (13 per step).
fn reference_trajectory(p: &MpcProblem, horizon: usize, dt: f64) -> Vec<f64> {
    let yaw0 = p.state.rpy.z;
    let (s, c) = yaw0.sin_cos();
    let r = &p.reference;
    let (vxw, vyw) = (c * r.vel_x - s * r.vel_y, s * r.vel_x + c * r.vel_y);
    let mut x = vec![0.0; 13 * horizon];
    for k in 0..horizon {
        let t = (k + 1) as f64 * dt;
        let o = 13 * k;
        x[o + 2] = yaw0 + r.yaw_rate * t;
        x[o + 3] = p.state.pos.x + vxw * t;
        x[o + 4] = p.state.pos.y + vyw * t;
        x[o + 5] = r.height;
        x[o + 8] = r.yaw_rate;
        x[o + 9] = vxw;
        x[o + 10] = vyw;
        x[o + 12] = GRAVITY;
    }
    x
}

/// The model predictive controller: configuration plus the last plan (for the fallback).
pub struct Mpc {
    robot: Robot,
    cfg: MpcConfig,
    last: Option<Vec<[Vector3<f64>; 4]>>,
}

impl Mpc {
    /// A controller for `robot` with settings `cfg`.
    pub fn new(robot: Robot, cfg: MpcConfig) -> Mpc {
        Mpc {
            robot,
            cfg,
            last: None,
        }
    }

    /// The settings.
    pub fn config(&self) -> &MpcConfig {
        &self.cfg
    }

    /// Builds the condensed QP for `p`, or says why it cannot be built (bad μ, no stance
    /// foot in the whole horizon, non-finite state).
    pub fn build(&self, p: &MpcProblem) -> Result<Qp, String> {
        self.build_per_foot(p, &[p.mu; 4])
    }

    /// [`Mpc::build`] with one friction coefficient per foot (leg order), `p.mu` unused: the
    /// cone of each stance foot uses its own μ, for ground whose friction differs under the
    /// feet (a foot on an oiled patch, the others on asphalt).
    pub fn build_per_foot(&self, p: &MpcProblem, mu: &[f64; 4]) -> Result<Qp, String> {
        let (h, dt) = (self.cfg.horizon, self.cfg.dt);
        if let Some(bad) = mu.iter().find(|m| !(m.is_finite() && **m > 0.0)) {
            return Err(format!(
                "friction coefficient {bad} is not a positive number"
            ));
        }
        if p.contacts.is_empty() {
            return Err("empty contact schedule".into());
        }
        let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        if !(finite(&p.state.rpy)
            && finite(&p.state.pos)
            && finite(&p.state.omega)
            && finite(&p.state.vel)
            && p.feet.iter().all(finite))
        {
            return Err("state or feet are not finite".into());
        }
        let contact = |k: usize| p.contacts[k.min(p.contacts.len() - 1)];
        let blocks: Vec<(usize, usize)> = (0..h)
            .flat_map(|k| (0..4).filter(move |&l| contact(k)[l]).map(move |l| (k, l)))
            .collect();
        if blocks.is_empty() {
            return Err("no foot is in stance anywhere in the horizon".into());
        }
        let nv = 3 * blocks.len();
        let (ad, bd) = discretise(&self.robot, &p.state, &p.feet, dt);
        // Forces are solved in units of `scale` newtons so the QP is well scaled.
        let scale = self.robot.mass * GRAVITY;
        // Ad^d·Bd, d = 0..h−1, and the free response Ad^(k+1)·x0.
        let mut apb = Vec::with_capacity(h);
        let mut cur = bd;
        for _ in 0..h {
            apb.push(cur);
            cur = ad * cur;
        }
        let x0 = SMatrix::<f64, 13, 1>::from_row_slice(&p.state.to_x(GRAVITY));
        let xref = reference_trajectory(p, h, dt);
        // Only weighted states enter the cost: keep their rows.
        let rows: Vec<(usize, f64)> = (0..13)
            .filter(|&i| self.cfg.state_weights[i] > 0.0)
            .map(|i| (i, self.cfg.state_weights[i].sqrt()))
            .collect();
        let nr = rows.len();
        let mut wb = DMatrix::<f64>::zeros(nr * h, nv);
        for (bi, &(k, leg)) in blocks.iter().enumerate() {
            for axis in 0..3 {
                let col = 3 * leg + axis;
                for j in k..h {
                    let m = &apb[j - k];
                    for (ri, &(si, w)) in rows.iter().enumerate() {
                        wb[(nr * j + ri, 3 * bi + axis)] = w * m[(si, col)] * scale;
                    }
                }
            }
        }
        let mut werr = DVector::<f64>::zeros(nr * h);
        let mut xf = x0;
        for j in 0..h {
            xf = ad * xf;
            for (ri, &(si, w)) in rows.iter().enumerate() {
                werr[nr * j + ri] = w * (xf[si] - xref[13 * j + si]);
            }
        }
        let mut hess = wb.tr_mul(&wb) * 2.0;
        let alpha = 2.0 * self.cfg.force_weight * scale * scale;
        for i in 0..nv {
            hess[(i, i)] += alpha;
        }
        let q: Vec<f64> = (wb.tr_mul(&werr) * 2.0).iter().copied().collect();
        // Upper triangle of P in CSC, column by column.
        let mut colptr = Vec::with_capacity(nv + 1);
        let mut rowval = Vec::with_capacity(nv * (nv + 1) / 2);
        let mut nzval = Vec::with_capacity(nv * (nv + 1) / 2);
        for j in 0..nv {
            colptr.push(rowval.len());
            for i in 0..=j {
                rowval.push(i);
                nzval.push(hess[(i, j)]);
            }
        }
        colptr.push(rowval.len());
        let pm = CscMatrix::new(nv, nv, colptr, rowval, nzval);
        let block_mu: Vec<f64> = blocks.iter().map(|&(_, leg)| mu[leg]).collect();
        let (a, b, cones) = constraints(&block_mu, self.robot.f_max / scale, self.cfg.cone);
        Ok(Qp {
            p: pm,
            q,
            a,
            b,
            cones,
            blocks,
            horizon: h,
            scale,
        })
    }

    /// Solves `p`. On failure the forces are the previous plan's next step (feet now in
    /// swing get none), or, with no previous plan, the weight shared by the stance feet.
    pub fn solve(&mut self, p: &MpcProblem) -> MpcSolution {
        self.solve_per_foot(p, &[p.mu; 4])
    }

    /// [`Mpc::solve`] with one friction coefficient per foot (see [`Mpc::build_per_foot`]).
    pub fn solve_per_foot(&mut self, p: &MpcProblem, mu: &[f64; 4]) -> MpcSolution {
        let t0 = Instant::now();
        let built = self.build_per_foot(p, mu);
        let build_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t1 = Instant::now();
        let solved = built.and_then(|qp| qp.solve(self.cfg.fast_solver));
        let solve_ms = t1.elapsed().as_secs_f64() * 1e3;
        match solved {
            Ok((forces, iterations)) => {
                self.last = Some(forces.clone());
                MpcSolution {
                    forces,
                    status: SolveStatus::Solved,
                    fallback: false,
                    build_ms,
                    solve_ms,
                    iterations,
                }
            }
            Err(why) => {
                let forces = self.fallback(p);
                self.last = Some(forces.clone());
                MpcSolution {
                    forces,
                    status: SolveStatus::Failed(why),
                    fallback: true,
                    build_ms,
                    solve_ms,
                    iterations: 0,
                }
            }
        }
    }

    fn fallback(&self, p: &MpcProblem) -> Vec<[Vector3<f64>; 4]> {
        let h = self.cfg.horizon;
        let now = p.contacts.first().copied().unwrap_or([false; 4]);
        let mut out = match &self.last {
            Some(prev) if prev.len() > 1 => {
                let mut v: Vec<_> = prev[1..].to_vec();
                v.push(*prev.last().unwrap_or(&[Vector3::zeros(); 4]));
                v
            }
            _ => {
                let n = now.iter().filter(|&&c| c).count().max(1) as f64;
                let fz = self.robot.mass * GRAVITY / n;
                vec![[Vector3::new(0.0, 0.0, fz); 4]; h]
            }
        };
        out.resize(h, [Vector3::zeros(); 4]);
        for (leg, &c) in now.iter().enumerate() {
            if !c {
                out[0][leg] = Vector3::zeros();
            }
        }
        out
    }
}

/// Cone rows for the stance blocks, block s with friction `mu[s]`: A, b and the cone list
/// (nonnegative rows first).
fn constraints(
    mu: &[f64],
    fz_max: f64,
    cone: Cone,
) -> (CscMatrix<f64>, Vec<f64>, Vec<SupportedConeT<f64>>) {
    let n = mu.len();
    let (mut ri, mut ci, mut vi) = (Vec::new(), Vec::new(), Vec::new());
    let mut push = |r: usize, c: usize, v: f64| {
        ri.push(r);
        ci.push(c);
        vi.push(v);
    };
    let (rows, b, cones) = match cone {
        Cone::Exact => {
            // Row s: fz ≤ fz_max. Rows n + 3s..: (μ fz, fx, fy) ∈ SOC(3).
            let mut b = vec![fz_max; n];
            b.extend(std::iter::repeat_n(0.0, 3 * n));
            for s in 0..n {
                let (x, y, z) = (3 * s, 3 * s + 1, 3 * s + 2);
                push(s, z, 1.0);
                push(n + 3 * s, z, -mu[s]);
                push(n + 3 * s + 1, x, -1.0);
                push(n + 3 * s + 2, y, -1.0);
            }
            let mut cones = vec![SupportedConeT::NonnegativeConeT(n)];
            cones.extend(std::iter::repeat_n(SupportedConeT::SecondOrderConeT(3), n));
            (4 * n, b, cones)
        }
        Cone::Pyramid => {
            // ±fx − μ fz ≤ 0, ±fy − μ fz ≤ 0, fz ≤ fz_max, −fz ≤ 0.
            let mut b = Vec::with_capacity(6 * n);
            for (s, &mu) in mu.iter().enumerate() {
                let (x, y, z) = (3 * s, 3 * s + 1, 3 * s + 2);
                let r = 6 * s;
                push(r, x, 1.0);
                push(r, z, -mu);
                push(r + 1, x, -1.0);
                push(r + 1, z, -mu);
                push(r + 2, y, 1.0);
                push(r + 2, z, -mu);
                push(r + 3, y, -1.0);
                push(r + 3, z, -mu);
                push(r + 4, z, 1.0);
                push(r + 5, z, -1.0);
                b.extend_from_slice(&[0.0, 0.0, 0.0, 0.0, fz_max, 0.0]);
            }
            (6 * n, b, vec![SupportedConeT::NonnegativeConeT(6 * n)])
        }
    };
    let a = CscMatrix::new_from_triplets(rows, 3 * n, ri, ci, vi);
    (a, b, cones)
}

/// The largest ‖f_t‖ − μ·f_z over the forces of the feet in `contacts` (N); `None` when
/// no foot is in stance. Positive means outside the exact cone.
pub fn cone_violation(forces: &[Vector3<f64>; 4], contacts: &[bool; 4], mu: f64) -> Option<f64> {
    (0..4)
        .filter(|&l| contacts[l])
        .map(|l| forces[l].xy().norm() - mu * forces[l].z)
        .reduce(f64::max)
}

/// A representative trot problem (mid-stride: FR + RL in stance for two steps, then the
/// other pair, and so on; body at 0.32 m moving at 0.4 m/s): what the benchmarks solve.
#[derive(Clone, Debug)]
pub struct ExampleProblem {
    /// The body.
    pub state: BodyState,
    /// Feet, world frame.
    pub feet: [Vector3<f64>; 4],
    /// Contact schedule over the horizon.
    pub contacts: Vec<[bool; 4]>,
}

impl ExampleProblem {
    /// The trot problem for `robot` over `horizon` steps.
    pub fn trot(robot: &Robot, horizon: usize) -> ExampleProblem {
        let state = BodyState {
            rpy: Vector3::new(0.01, -0.02, 0.05),
            pos: Vector3::new(0.0, 0.0, 0.31),
            omega: Vector3::new(0.05, -0.1, 0.0),
            vel: Vector3::new(0.4, 0.02, -0.01),
        };
        let feet = robot
            .stance_feet_body()
            .map(|f| Vector3::new(f.x, f.y, 0.0) + Vector3::new(state.pos.x, state.pos.y, 0.0));
        let a = [true, false, false, true];
        let b = [false, true, true, false];
        let contacts = (0..horizon)
            .map(|k| if (k / 2) % 2 == 0 { a } else { b })
            .collect();
        ExampleProblem {
            state,
            feet,
            contacts,
        }
    }

    /// The MPC problem with friction `mu` and the paper's task.
    pub fn problem(&self, mu: f64) -> MpcProblem<'_> {
        MpcProblem {
            state: self.state,
            feet: self.feet,
            contacts: &self.contacts,
            mu,
            reference: Reference::paper(),
        }
    }
}
