//! Planner configuration, its validation, and the two things derived from it that the CPU
//! and GPU paths share bit for bit: the per-cell cost table and the GPU uniform block.

use crate::{Error, Result};

/// Which MPPI variant samples the controls.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Variant {
    /// Smooth MPPI (Kim et al. 2022): noise on the action *derivative*, integrated into the
    /// command, so every sampled control sequence is smooth.
    #[default]
    Smooth,
    /// Vanilla MPPI: independent noise on each action.
    Vanilla,
}

/// Everything that shapes a planning cycle. `Default` is the paper's setting
/// (K = 1024, T = 100, dt = 0.05 s, v ≤ 2 m/s, |ω| ≤ 3 rad/s) with the limits and critics
/// of a wheeled robot whose camera looks forward: reversing at most 0.3 m/s (Nav2's
/// `vx_min` is −0.35) and charged for, accelerations bounded, turning charged a little, and
/// a rollout that has reached the goal charged for any further motion.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlannerConfig {
    /// Number of sampled trajectories K per cycle.
    pub samples: usize,
    /// Horizon T in steps.
    pub horizon: usize,
    /// Step length (s).
    pub dt: f32,
    /// Forward speed limit v ≤ v_max (m/s).
    pub v_max: f32,
    /// Reverse speed limit v ≥ v_min (m/s, ≤ 0; 0 forbids reversing). Default −0.3: a robot
    /// whose camera looks forward may back off a little but not drive onto unseen ground.
    pub v_min: f32,
    /// Yaw-rate limit |ω| ≤ w_max (rad/s).
    pub w_max: f32,
    /// Acceleration limit |Δv| ≤ accel_v_max·dt per step (m/s²).
    pub accel_v_max: f32,
    /// Angular acceleration limit |Δω| ≤ accel_w_max·dt per step (rad/s²).
    pub accel_w_max: f32,
    /// Temperature λ of the weights softmax(−(c − min c)/λ).
    pub lambda: f32,
    /// Noise std on v: on dv/dt (m/s²) for [`Variant::Smooth`], on v (m/s) for Vanilla.
    pub sigma_v: f32,
    /// Noise std on ω: on dω/dt (rad/s²) for Smooth, on ω (rad/s) for Vanilla.
    pub sigma_w: f32,
    /// Smooth or vanilla MPPI.
    pub variant: Variant,
    /// Weight of the running distance to the goal (per metre per second).
    pub w_goal: f32,
    /// Weight of the distance to the goal at the end of the horizon (per metre).
    pub w_terminal: f32,
    /// Weight of terrain cost: a cell of cost 252 costs this much per metre driven over it
    /// (cell costs 1…252 scale linearly).
    pub w_terrain: f32,
    /// Cost of one step spent in a lethal (254) or inscribed (253) cell, or outside the map.
    pub w_lethal: f32,
    /// Cost of one step spent in an unknown (255) cell.
    pub w_unknown: f32,
    /// Weight of the action smoothness Σ‖a_{t} − a_{t−1}‖² (a_{−1} is the last command).
    pub w_smooth: f32,
    /// Prefer-forward critic: cost per metre driven in reverse.
    pub w_forward: f32,
    /// Twirling critic: cost per radian turned.
    pub w_twirl: f32,
    /// Goal-heading critic: cost per second of (1 − cos(θ − goal_yaw)) while within
    /// `heading_radius` of the goal; only with a `goal_yaw`.
    pub w_heading: f32,
    /// The heading wanted at the goal (rad), if any.
    pub goal_yaw: Option<f32>,
    /// Distance to the goal within which the goal-heading critic counts (m).
    pub heading_radius: f32,
    /// Distance at which the goal counts as reached (m): [`Plan::reached_goal`]
    /// (super::Plan::reached_goal) and the stop-at-goal critic use it.
    pub goal_tolerance: f32,
    /// Stop-at-goal critic: once a rollout has come within `goal_tolerance`, each of its
    /// later steps costs this per metre driven and per radian turned, and the goal terms
    /// (running, terminal, path) no longer count: standing still there costs nothing.
    pub w_stop: f32,
    /// Path-follow critic: with a global path, the cost per metre of the path's
    /// cost-to-go (terrain-weighted) from a rollout's last pose; it then replaces the
    /// straight-line terminal term. 0 turns the global path off.
    pub w_path_follow: f32,
    /// Path-align critic: with a global path, the cost per second of (1 − cos) between the
    /// heading and the path's direction at the rollout's cell, every
    /// [`PATH_ALIGN_STRIDE`]-th step.
    pub w_path_align: f32,
    /// The global path crosses unknown cells (Nav2's `allow_unknown`), as cells of
    /// `path_unknown_cost`.
    pub path_allow_unknown: bool,
    /// The costmap_2d cost (0..=252) unknown cells have for the global path.
    pub path_unknown_cost: u8,
    /// Blind zone: unknown cells within this distance of the robot's pose (m) are planned
    /// on as free — the robot stands on them (its footprint) though the camera cannot see
    /// them. 0 turns it off.
    pub blind_radius: f32,
    /// Blind zone ahead: unknown cells in the strip from the pose to this distance ahead
    /// (m), `blind_radius` to either side, are free too (the near field below the camera's
    /// view; `navigate` sets it from the camera).
    pub blind_ahead: f32,
    /// Return the lowest-cost sample instead of the weighted mean when the mean costs more
    /// ([`Plan::source`](super::Plan::source) says which). Not done by the GPU robot loop,
    /// whose map lives on the device (it returns the mean).
    pub best_sample_fallback: bool,
    /// Seed of the noise; with the cycle counter, the sample and the step it keys the hash.
    pub seed: u32,
    /// Whether [`Plan::best_trajectory`](super::Plan::best_trajectory) is filled in (the GPU
    /// then reads back the lowest-cost sample too).
    pub best_trajectory: bool,
    /// Warm start by shifting (the robot is assumed to have applied the first command for
    /// `dt`). `false` re-optimises the same sequence, for offline planning from one pose.
    pub shift: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            samples: 1024,
            horizon: 100,
            dt: 0.05,
            v_max: 2.0,
            v_min: -0.3,
            w_max: 3.0,
            accel_v_max: 3.0,
            accel_w_max: 6.0,
            lambda: 1.0,
            sigma_v: 2.0,
            sigma_w: 3.0,
            variant: Variant::Smooth,
            w_goal: 1.0,
            w_terminal: 4.0,
            w_terrain: 8.0,
            w_lethal: 1000.0,
            w_unknown: 20.0,
            w_smooth: 1.0,
            w_forward: 5.0,
            w_twirl: 0.3,
            w_heading: 2.0,
            goal_yaw: None,
            heading_radius: 0.6,
            goal_tolerance: 0.25,
            w_stop: 5.0,
            w_path_follow: 4.0,
            w_path_align: 0.0,
            path_allow_unknown: true,
            path_unknown_cost: 200,
            blind_radius: 0.4,
            blind_ahead: 0.0,
            best_sample_fallback: true,
            seed: 0,
            best_trajectory: false,
            shift: true,
        }
    }
}

impl PlannerConfig {
    /// The defaults of `variant`: [`PlannerConfig::default`] for Smooth MPPI,
    /// [`PlannerConfig::vanilla`] for vanilla. What `rsnet plan` and the Python `Planner`
    /// start from before applying the settings they are given.
    pub fn for_variant(variant: Variant) -> Self {
        match variant {
            Variant::Smooth => PlannerConfig::default(),
            Variant::Vanilla => PlannerConfig::vanilla(),
        }
    }

    /// Vanilla MPPI with noise on the actions themselves (0.8 m/s, 1 rad/s) and no
    /// smoothness cost: with independent per-step noise Σ‖Δa‖² would mostly score the noise.
    pub fn vanilla() -> Self {
        PlannerConfig {
            variant: Variant::Vanilla,
            sigma_v: 0.8,
            sigma_w: 1.0,
            w_smooth: 0.0,
            ..PlannerConfig::default()
        }
    }
}

/// Largest K and T accepted (buffers are K·T·2 floats; the hash counter holds 2T).
pub const MAX_SAMPLES: usize = 1 << 20;
/// Largest horizon accepted.
pub const MAX_HORIZON: usize = 1 << 16;
/// Largest K·T accepted: the sampled actions alone are K·T·2 floats (256 MiB at this cap;
/// the paper's setting is 1024 × 100).
pub const MAX_ROLLOUT_STEPS: usize = 1 << 25;
/// Largest step length (s).
pub const MAX_DT: f32 = 10.0;
/// Largest speed (m/s) and yaw-rate (rad/s) limit.
pub const MAX_RATE: f32 = 100.0;
/// Largest acceleration limit (m/s², rad/s²).
pub const MAX_ACCEL: f32 = 1e4;
/// Largest distance setting (goal tolerance, heading radius) (m).
pub const MAX_DISTANCE: f32 = 1e3;
/// Largest |goal_yaw| (rad).
pub const MAX_YAW: f32 = 1e3;
/// The path-align critic counts every this many steps (its field read is a gather).
pub const PATH_ALIGN_STRIDE: u32 = 10;
/// Smallest and largest temperature λ.
pub const LAMBDA_RANGE: (f32, f32) = (1e-6, 1e9);
/// Largest noise standard deviation.
pub const MAX_SIGMA: f32 = 1e3;
/// Largest cost weight. With the other bounds and maps within
/// [`super::costmap::MAX_WORLD_COORD`], no rollout cost can overflow f32.
pub const MAX_WEIGHT: f32 = 1e6;

impl PlannerConfig {
    /// Checks every field alone and the product K·T that sizes the buffers; the message
    /// names the field, the value and the limit. Every planner checks its configuration
    /// with this, so the CLI and library callers get the same answer.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Planner(m));
        if self.samples == 0 {
            return bad("samples must be at least 1 (got 0)".into());
        }
        if self.samples > MAX_SAMPLES {
            return bad(format!("samples {} exceeds {MAX_SAMPLES}", self.samples));
        }
        if self.horizon == 0 {
            return bad("horizon must be at least 1 step (got 0)".into());
        }
        if self.horizon > MAX_HORIZON {
            return bad(format!("horizon {} exceeds {MAX_HORIZON}", self.horizon));
        }
        let steps = self.samples.saturating_mul(self.horizon);
        if steps > MAX_ROLLOUT_STEPS {
            return bad(format!(
                "samples × horizon = {} × {} = {steps} exceeds {MAX_ROLLOUT_STEPS} (the rollout buffers hold samples × horizon × 2 floats)",
                self.samples, self.horizon
            ));
        }
        let ranged = [
            ("dt", self.dt, f32::MIN_POSITIVE, MAX_DT),
            ("v_max", self.v_max, f32::MIN_POSITIVE, MAX_RATE),
            ("v_min", self.v_min, -MAX_RATE, 0.0),
            ("w_max", self.w_max, f32::MIN_POSITIVE, MAX_RATE),
            (
                "accel_v_max",
                self.accel_v_max,
                f32::MIN_POSITIVE,
                MAX_ACCEL,
            ),
            (
                "accel_w_max",
                self.accel_w_max,
                f32::MIN_POSITIVE,
                MAX_ACCEL,
            ),
            ("lambda", self.lambda, LAMBDA_RANGE.0, LAMBDA_RANGE.1),
            ("sigma_v", self.sigma_v, 0.0, MAX_SIGMA),
            ("sigma_w", self.sigma_w, 0.0, MAX_SIGMA),
            ("w_goal", self.w_goal, 0.0, MAX_WEIGHT),
            ("w_terminal", self.w_terminal, 0.0, MAX_WEIGHT),
            ("w_terrain", self.w_terrain, 0.0, MAX_WEIGHT),
            ("w_lethal", self.w_lethal, 0.0, MAX_WEIGHT),
            ("w_unknown", self.w_unknown, 0.0, MAX_WEIGHT),
            ("w_smooth", self.w_smooth, 0.0, MAX_WEIGHT),
            ("w_forward", self.w_forward, 0.0, MAX_WEIGHT),
            ("w_twirl", self.w_twirl, 0.0, MAX_WEIGHT),
            ("w_heading", self.w_heading, 0.0, MAX_WEIGHT),
            ("w_stop", self.w_stop, 0.0, MAX_WEIGHT),
            ("heading_radius", self.heading_radius, 0.0, MAX_DISTANCE),
            ("goal_tolerance", self.goal_tolerance, 0.0, MAX_DISTANCE),
            ("goal_yaw", self.goal_yaw.unwrap_or(0.0), -MAX_YAW, MAX_YAW),
            ("w_path_follow", self.w_path_follow, 0.0, MAX_WEIGHT),
            ("w_path_align", self.w_path_align, 0.0, MAX_WEIGHT),
            ("blind_radius", self.blind_radius, 0.0, MAX_DISTANCE),
            ("blind_ahead", self.blind_ahead, 0.0, MAX_DISTANCE),
        ];
        for (name, v, lo, hi) in ranged {
            if !(v.is_finite() && v >= lo && v <= hi) {
                let lo = if lo == f32::MIN_POSITIVE {
                    "> 0".to_string()
                } else {
                    format!(">= {lo}")
                };
                return bad(format!("{name} must be finite, {lo} and <= {hi} (got {v})"));
            }
        }
        if self.path_unknown_cost > super::costmap::MAX_NON_OBSTACLE {
            return bad(format!(
                "path_unknown_cost must be a non-obstacle cost 0..=252 (got {})",
                self.path_unknown_cost
            ));
        }
        let turn = self.w_max * self.dt;
        if turn > super::dynamics::MAX_STEP_TURN {
            return bad(format!(
                "w_max * dt = {turn} rad per step exceeds {} (use a shorter dt)",
                super::dynamics::MAX_STEP_TURN
            ));
        }
        Ok(())
    }

    /// The per-cell cost table, indexed by the u8 cell value: entry `c` is the cost per metre
    /// driven (terrain), entry `256 + c` the cost per step (lethal, inscribed, unknown).
    /// Out-of-map positions use entry 254 (lethal). Both paths read this same table.
    pub fn cell_cost_table(&self) -> [f32; 512] {
        let mut t = [0.0f32; 512];
        for (c, e) in t.iter_mut().enumerate().take(253) {
            *e = self.w_terrain * (c as f32 / 252.0);
        }
        t[256 + 253] = self.w_lethal;
        t[256 + 254] = self.w_lethal;
        t[256 + 255] = self.w_unknown;
        t
    }
}

/// The uniform block of the WGSL kernels (`Params` in `shaders/mppi_rollout.wgsl`); all
/// scalars, 16-byte multiple, field order shared with the shaders.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GpuParams {
    /// K.
    pub samples: u32,
    /// T.
    pub horizon: u32,
    /// Noise seed.
    pub seed: u32,
    /// Planning cycle counter (noise key).
    pub cycle: u32,
    /// 1 for Smooth MPPI, 0 for vanilla.
    pub smooth_mode: u32,
    /// Map width (cells).
    pub map_w: u32,
    /// Map height (cells).
    pub map_h: u32,
    /// 1: the update writes the shifted sequence as the next nominal; 0: unshifted.
    pub shift: u32,
    /// Step (s).
    pub dt: f32,
    /// Speed limit.
    pub v_max: f32,
    /// Yaw-rate limit.
    pub w_max: f32,
    /// 1/λ.
    pub inv_lambda: f32,
    /// Noise std (v channel).
    pub sigma_v: f32,
    /// Noise std (ω channel).
    pub sigma_w: f32,
    /// 1/resolution.
    pub inv_res: f32,
    /// Map origin x.
    pub origin_x: f32,
    /// Map origin y.
    pub origin_y: f32,
    /// Start x.
    pub x0: f32,
    /// Start y.
    pub y0: f32,
    /// Start θ.
    pub th0: f32,
    /// Goal x.
    pub gx: f32,
    /// Goal y.
    pub gy: f32,
    /// Last command v.
    pub a_prev_v: f32,
    /// Last command ω.
    pub a_prev_w: f32,
    /// Running goal weight.
    pub w_goal: f32,
    /// Terminal goal weight.
    pub w_terminal: f32,
    /// Smoothness weight.
    pub w_smooth: f32,
    /// Reverse speed limit (≤ 0).
    pub v_min: f32,
    /// Largest speed change per step, accel_v_max·dt.
    pub dv_max: f32,
    /// Largest yaw-rate change per step, accel_w_max·dt.
    pub dw_max: f32,
    /// Prefer-forward weight.
    pub w_forward: f32,
    /// Twirling weight.
    pub w_twirl: f32,
    /// Goal-heading weight (0 without a goal yaw).
    pub w_heading: f32,
    /// cos(goal yaw).
    pub goal_cos: f32,
    /// sin(goal yaw).
    pub goal_sin: f32,
    /// Goal-heading radius (m).
    pub heading_radius: f32,
    /// Goal tolerance (m).
    pub goal_tol: f32,
    /// Stop-at-goal weight.
    pub w_stop: f32,
    /// Path-follow weight (0 without a global path).
    pub w_path_follow: f32,
    /// Path-align weight (0 without a global path).
    pub w_path_align: f32,
    /// The path-align critic counts every `path_stride`-th step.
    pub path_stride: u32,
    /// The path-follow cost-to-go off the map (and where the goal cannot be reached).
    pub path_cap: f32,
    /// Padding.
    pub _pad2: f32,
    /// Padding.
    pub _pad3: f32,
}
