//! Unicycle / skid-steer kinematics and the polynomial sine/cosine that the CPU planner and
//! `shaders/mppi_rollout.wgsl` both use, so that both paths integrate the same trajectories.
//!
//! A skid-steer base is modelled by the same kinematics (its wheel speeds map one-to-one to
//! (v, ω)); the limits |v| ≤ v_max, |ω| ≤ ω_max bound the command.
//!
//! Every function here is written with explicit f32 operations in a fixed order; the WGSL
//! mirrors it line by line (`sincos_poly`, `unicycle_step`). Changing one means changing both.
// The polynomial coefficients are written as the WGSL writes them.
#![allow(clippy::excessive_precision)]

/// π in f32.
pub const PI: f32 = std::f32::consts::PI;
/// π/2 in f32.
pub const HALF_PI: f32 = std::f32::consts::FRAC_PI_2;
/// 2π in f32.
pub const TAU: f32 = std::f32::consts::TAU;
/// 1/(2π) in f32.
#[allow(clippy::excessive_precision)]
pub const INV_TAU: f32 = 0.159_154_943_091_895; // the same decimal as the WGSL constant

/// A robot pose in the map frame: position (m) and heading (rad, counter-clockwise from +x).
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct State {
    /// x (m).
    pub x: f32,
    /// y (m).
    pub y: f32,
    /// Heading θ (rad).
    pub theta: f32,
}

/// A velocity command: forward speed v (m/s) and yaw rate ω (rad/s).
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Control {
    /// Forward speed (m/s).
    pub v: f32,
    /// Yaw rate (rad/s).
    pub w: f32,
}

/// sin(x) and cos(x) for any finite x, to about 5e-7 absolute: reduction to [-π, π) with
/// `floor(x/2π + 0.5)`, then [`sincos_pi`].
#[inline(always)]
pub fn sincos(x: f32) -> (f32, f32) {
    let k = (x * INV_TAU + 0.5).floor();
    sincos_pi(x - k * TAU)
}

/// sin(r) and cos(r) for r in [-π, π]: a fold to [-π/2, π/2] (sin(π−r) = sin r,
/// cos(π−r) = −cos r), then Taylor polynomials of degree 11 (sin) and 12 (cos). Written with
/// selects so that lane loops vectorise; no libm call (WGSL's sin/cos differ per driver).
#[inline(always)]
pub fn sincos_pi(r: f32) -> (f32, f32) {
    let hi = r > HALF_PI;
    let lo = r < -HALF_PI;
    let rf = if hi {
        PI - r
    } else if lo {
        -PI - r
    } else {
        r
    };
    let sgn = if hi || lo { -1.0f32 } else { 1.0f32 };
    let r2 = rf * rf;
    let s = rf
        * (1.0
            + r2 * (-1.666_666_7e-1
                + r2 * (8.333_333_3e-3
                    + r2 * (-1.984_127e-4 + r2 * (2.755_732e-6 + r2 * (-2.505_210_8e-8))))));
    let c = 1.0
        + r2 * (-0.5
            + r2 * (4.166_666_8e-2
                + r2 * (-1.388_888_9e-3
                    + r2 * (2.480_158_7e-5 + r2 * (-2.755_732e-7 + r2 * 2.087_675_7e-9)))));
    (s, sgn * c)
}

/// The largest turn per step |ω|·dt the rollout accepts (rad): [`sincos_small`] is exact to
/// float rounding up to here (Taylor remainder < 1e-8).
pub const MAX_STEP_TURN: f32 = 0.5;

/// sin(d) and cos(d) for a small angle |d| ≤ [`MAX_STEP_TURN`] (Taylor degree 7 and 8).
#[inline(always)]
pub fn sincos_small(d: f32) -> (f32, f32) {
    let d2 = d * d;
    let s = d * (1.0 + d2 * (-1.666_666_7e-1 + d2 * (8.333_333_3e-3 + d2 * (-1.984_127e-4))));
    let c =
        1.0 + d2 * (-0.5 + d2 * (4.166_666_8e-2 + d2 * (-1.388_888_9e-3 + d2 * 2.480_158_7e-5)));
    (s, c)
}

/// One explicit-Euler step of the unicycle with the heading carried as (sin θ, cos θ): the
/// translation uses the heading at the start of the step, then the heading is rotated by
/// ω·dt. Rotating (sin, cos) by a small-angle polynomial is half the work of a full sin/cos
/// of θ per step; the WGSL does the same.
#[inline(always)]
pub fn step(x: f32, y: f32, s: f32, c: f32, v: f32, w: f32, dt: f32) -> (f32, f32, f32, f32) {
    let nx = x + v * c * dt;
    let ny = y + v * s * dt;
    let (sd, cd) = sincos_small(w * dt);
    (nx, ny, s * cd + c * sd, c * cd - s * sd)
}

/// Integrates `controls` from `start` with [`step`], as the rollouts do: returns
/// `controls.len() + 1` poses (start included); θ is accumulated as θ + ω·dt.
pub fn integrate(start: State, controls: &[Control], dt: f32) -> Vec<State> {
    let mut out = Vec::with_capacity(controls.len() + 1);
    let (mut x, mut y, mut th) = (start.x, start.y, start.theta);
    let (mut s, mut c) = sincos(wrap_angle(start.theta));
    out.push(start);
    for u in controls {
        (x, y, s, c) = step(x, y, s, c, u.v, u.w, dt);
        th += u.w * dt;
        out.push(State { x, y, theta: th });
    }
    out
}

/// Wraps an angle into [-π, π).
pub fn wrap_angle(a: f32) -> f32 {
    let k = (a * INV_TAU + 0.5).floor();
    a - k * TAU
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sincos_matches_libm() {
        let mut worst = 0.0f32;
        for i in -20000..=20000 {
            let x = i as f32 * 1.0e-3;
            let (s, c) = sincos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < 2e-6, "worst error {worst}");
    }

    #[test]
    fn straight_line_and_turn() {
        let p = integrate(State::default(), &[Control { v: 1.0, w: 0.0 }; 10], 0.1);
        assert!((p[10].x - 1.0).abs() < 1e-5 && p[10].y.abs() < 1e-6);
        // A full circle at v = 1, ω = 1 comes back near the start (Euler error is O(dt)).
        let n = (TAU / 0.001).round() as usize;
        assert!(sincos_small(0.5).0 - 0.5f32.sin() < 1e-7);
        let p = integrate(
            State::default(),
            &vec![Control { v: 1.0, w: 1.0 }; n],
            0.001,
        );
        let e = p[n];
        assert!(e.x.abs() < 0.01 && e.y.abs() < 0.01, "{e:?}");
    }
}
