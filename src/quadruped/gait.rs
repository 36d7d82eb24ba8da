//! The trot: which feet are in stance when, where a swing foot lands (Raibert's heuristic)
//! and the path it swings along.

use nalgebra::Vector3;

/// A periodic gait: each leg is in stance for `duty` of the period, starting at its offset.
/// Before `start_s` every foot stands.
#[derive(Clone, Debug, PartialEq)]
pub struct Gait {
    /// Period, s.
    pub period: f64,
    /// Fraction of the period a foot is in stance.
    pub duty: f64,
    /// Phase at which each leg's stance begins (fraction of the period).
    pub offsets: [f64; 4],
    /// Standing time before the gait starts, s.
    pub start_s: f64,
}

/// A leg's place in the gait at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegPhase {
    /// In stance (else swing).
    pub stance: bool,
    /// Progress through the current stance or swing, 0..1.
    pub progress: f64,
    /// Time left in the current stance or swing, s.
    pub remaining_s: f64,
}

impl Gait {
    /// The paper's trot at 2.75 Hz: diagonal pairs (FR+RL, FL+RR) alternate, half a period
    /// in stance each, from the first instant (a standing start followed by a sudden trot
    /// dropped the body by up to 7 cm on ice at the first swing).
    pub fn trot() -> Gait {
        Gait {
            period: 1.0 / 2.75,
            duty: 0.5,
            offsets: [0.0, 0.5, 0.5, 0.0],
            start_s: 0.0,
        }
    }

    /// All four feet in stance all the time.
    pub fn stand() -> Gait {
        Gait {
            period: 1.0,
            duty: 1.0,
            offsets: [0.0; 4],
            start_s: f64::INFINITY,
        }
    }

    /// Stance time of one step, s.
    pub fn stance_s(&self) -> f64 {
        self.period * self.duty
    }

    /// Swing time of one step, s.
    pub fn swing_s(&self) -> f64 {
        self.period * (1.0 - self.duty)
    }

    /// Where `leg` is in the gait at time `t`.
    pub fn phase(&self, t: f64, leg: usize) -> LegPhase {
        if t < self.start_s || self.duty >= 1.0 {
            return LegPhase {
                stance: true,
                progress: 0.0,
                remaining_s: (self.start_s - t).max(0.0) + self.stance_s(),
            };
        }
        let ph = ((t - self.start_s) / self.period + 1.0 - self.offsets[leg]).rem_euclid(1.0);
        if ph < self.duty {
            LegPhase {
                stance: true,
                progress: ph / self.duty,
                remaining_s: (self.duty - ph) * self.period,
            }
        } else {
            let p = (ph - self.duty) / (1.0 - self.duty);
            LegPhase {
                stance: false,
                progress: p,
                remaining_s: (1.0 - ph) * self.period,
            }
        }
    }

    /// Stance flags of the four legs at `t`.
    pub fn contacts(&self, t: f64) -> [bool; 4] {
        std::array::from_fn(|l| self.phase(t, l).stance)
    }

    /// The MPC's contact schedule: step 0 is the contact state now; step k ≥ 1 is the state
    /// at the middle of [t + k·dt, t + (k+1)·dt).
    pub fn schedule(&self, t: f64, horizon: usize, dt: f64) -> Vec<[bool; 4]> {
        (0..horizon)
            .map(|k| {
                if k == 0 {
                    self.contacts(t)
                } else {
                    self.contacts(t + (k as f64 + 0.5) * dt)
                }
            })
            .collect()
    }
}

/// Raibert foothold (world frame, on the ground z = 0): under the shoulder where it will
/// be at touchdown, half a stance ahead of it at the current velocity, plus a correction
/// `gain`·(v − v_des) clamped to ±`clamp` m.
pub fn raibert_foothold(
    shoulder_now: Vector3<f64>,
    vel: Vector3<f64>,
    vel_des: Vector3<f64>,
    time_to_touchdown: f64,
    stance_s: f64,
    gain: f64,
    clamp: f64,
) -> Vector3<f64> {
    let corr = (vel - vel_des) * gain;
    let c = |v: f64| v.clamp(-clamp, clamp);
    let p = shoulder_now + vel * time_to_touchdown + vel * (0.5 * stance_s);
    Vector3::new(p.x + c(corr.x), p.y + c(corr.y), 0.0)
}

/// A point on the swing path from `from` to `to`, rising `height` above the higher end:
/// smooth-step (cubic Bézier) in the plane, up then down in z. `s` is progress 0..1 and
/// `duration` the swing time, for the velocity. Returns (position, velocity).
pub fn swing_path(
    from: Vector3<f64>,
    to: Vector3<f64>,
    height: f64,
    s: f64,
    duration: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let s = s.clamp(0.0, 1.0);
    let bez = |u: f64| u * u * (3.0 - 2.0 * u);
    let dbez = |u: f64| 6.0 * u * (1.0 - u);
    let mut p = from + (to - from) * bez(s);
    let mut v = (to - from) * (dbez(s) / duration);
    let top = from.z.max(to.z) + height;
    if s < 0.5 {
        let u = 2.0 * s;
        p.z = from.z + (top - from.z) * bez(u);
        v.z = (top - from.z) * dbez(u) * 2.0 / duration;
    } else {
        let u = 2.0 * s - 1.0;
        p.z = top + (to.z - top) * bez(u);
        v.z = (to.z - top) * dbez(u) * 2.0 / duration;
    }
    (p, v)
}
