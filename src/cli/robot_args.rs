//! The planner's robot limits and critic weights as flags, shared by `plan`, `navigate`,
//! `gridworld` and `ros2`: each flag left out keeps [`PlannerConfig`]'s value (see
//! docs/planner.md for what each does).

use crate::planner::PlannerConfig;

/// Robot limits and critic weights (each overrides the library's default when given).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct RobotArgs {
    /// Forward speed limit (m/s) [default 2].
    #[arg(long, value_name = "M/S")]
    pub v_max: Option<f32>,
    /// Reverse speed limit (m/s, ≤ 0; 0 forbids reversing) [default -0.3].
    #[arg(long, value_name = "M/S", allow_hyphen_values = true)]
    pub v_min: Option<f32>,
    /// Yaw-rate limit (rad/s) [default 3].
    #[arg(long, value_name = "RAD/S")]
    pub w_max: Option<f32>,
    /// Acceleration limit (m/s²) [default 3].
    #[arg(long, value_name = "M/S2")]
    pub accel_v_max: Option<f32>,
    /// Angular acceleration limit (rad/s²) [default 6].
    #[arg(long, value_name = "RAD/S2")]
    pub accel_w_max: Option<f32>,
    /// Prefer-forward critic: cost per metre driven in reverse [default 5].
    #[arg(long, value_name = "W")]
    pub w_forward: Option<f32>,
    /// Twirling critic: cost per radian turned [default 0.3].
    #[arg(long, value_name = "W")]
    pub w_twirl: Option<f32>,
    /// Stop-at-goal critic: cost per metre or radian moved after reaching the goal [default 5].
    #[arg(long, value_name = "W")]
    pub w_stop: Option<f32>,
    /// The heading wanted at the goal (rad); turns on the goal-heading critic.
    #[arg(long, value_name = "RAD", allow_hyphen_values = true)]
    pub goal_yaw: Option<f32>,
    /// Goal-heading critic: cost per second of (1 − cos heading error) near the goal [default 2].
    #[arg(long, value_name = "W")]
    pub w_heading: Option<f32>,
    /// Distance at which the goal counts as reached (m) [default 0.25].
    #[arg(long, value_name = "M")]
    pub goal_tolerance: Option<f32>,
    /// Return the weighted mean even when the best sampled rollout costs less.
    #[arg(long)]
    pub no_best_sample_fallback: bool,
    /// Blind zone: unknown cells within this distance of the pose are planned on as free
    /// (m; 0 turns it off) [default 0.4].
    #[arg(long, value_name = "M")]
    pub blind_radius: Option<f32>,
    /// Plan without the global path (the path critics off).
    #[arg(long)]
    pub no_global_path: bool,
}

impl RobotArgs {
    /// `cfg` with the given flags' values.
    pub fn apply(&self, cfg: PlannerConfig) -> PlannerConfig {
        let or = |o: Option<f32>, d: f32| o.unwrap_or(d);
        PlannerConfig {
            v_max: or(self.v_max, cfg.v_max),
            v_min: or(self.v_min, cfg.v_min),
            w_max: or(self.w_max, cfg.w_max),
            accel_v_max: or(self.accel_v_max, cfg.accel_v_max),
            accel_w_max: or(self.accel_w_max, cfg.accel_w_max),
            w_forward: or(self.w_forward, cfg.w_forward),
            w_twirl: or(self.w_twirl, cfg.w_twirl),
            w_stop: or(self.w_stop, cfg.w_stop),
            goal_yaw: self.goal_yaw.or(cfg.goal_yaw),
            w_heading: or(self.w_heading, cfg.w_heading),
            goal_tolerance: or(self.goal_tolerance, cfg.goal_tolerance),
            best_sample_fallback: cfg.best_sample_fallback && !self.no_best_sample_fallback,
            blind_radius: or(self.blind_radius, cfg.blind_radius),
            w_path_follow: if self.no_global_path {
                0.0
            } else {
                cfg.w_path_follow
            },
            w_path_align: if self.no_global_path {
                0.0
            } else {
                cfg.w_path_align
            },
            ..cfg
        }
    }
}

/// Prints the plan's goal warning (if any) on stderr as `rsnet <cmd>: warning: …`, and with
/// `require_goal` turns an unreached goal into an error (after the caller printed its output).
pub fn goal_verdict(
    cmd: &str,
    plan: &crate::planner::Plan,
    require_goal: bool,
) -> crate::Result<()> {
    let Some(w) = plan.goal_warning() else {
        return Ok(());
    };
    eprintln!("rsnet {cmd}: warning: {w}");
    if require_goal {
        return Err(crate::Error::Planner(format!("{w} (--require-goal)")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_left_out_keep_the_defaults_and_given_ones_replace_them() {
        let d = PlannerConfig::default();
        assert_eq!(RobotArgs::default().apply(d.clone()), d);
        let a = RobotArgs {
            v_min: Some(0.0),
            goal_yaw: Some(1.5),
            w_twirl: Some(2.0),
            no_best_sample_fallback: true,
            ..RobotArgs::default()
        };
        let c = a.apply(d.clone());
        assert_eq!(
            (c.v_min, c.goal_yaw, c.w_twirl, c.best_sample_fallback),
            (0.0, Some(1.5), 2.0, false)
        );
        assert_eq!((c.v_max, c.w_stop), (d.v_max, d.w_stop));
    }
}
