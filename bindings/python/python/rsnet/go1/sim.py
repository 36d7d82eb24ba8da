"""An articulated Unitree Go1 in MuJoCo, walked by the crate's friction-cone MPC.

The loop (1 kHz, MuJoCo's 1 ms step):

- body state from the simulator: whole-body CoM position and velocity, trunk roll/pitch/yaw
  and angular velocity (world frame);
- contact state from MuJoCo's contacts (a foot touching a ground geom with more than
  ``CONTACT_N`` newtons), combined with the trot schedule: a leg is in stance when the
  schedule says stance *and* the foot touches; a scheduled stance without contact (late
  touchdown) keeps reaching down;
- ``rsnet.QuadrupedMpc`` (the Rust MPC, its own nominal 12 kg and
  diag(0.081, 0.268, 0.302) kg m^2, not the simulated 13.1 kg robot) re-solved every
  ``mpc_period`` s and whenever the stance set changes; stance legs apply tau = J^T(-f) with
  J MuJoCo's foot-site Jacobian (``mj_jacSite``);
- swing legs: Raibert foothold, a cubic swing path 0.10 m high, analytic leg IK and joint PD
  with the path's velocity as feed-forward plus MuJoCo's bias forces (gravity, Coriolis);
- every torque clipped to the motor's limit (23.7 / 23.7 / 35.55 N m).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

import mujoco

from .. import QuadrupedMpc

MODEL_PATH = os.path.join(os.path.dirname(__file__), "go1.xml")
LEGS = ("FR", "FL", "RR", "RL")
#: hip (abduction) joints in the trunk frame, m (go1_description const.xacro)
HIPS = np.array([[0.1881, -0.04675, 0.0], [0.1881, 0.04675, 0.0],
                 [-0.1881, -0.04675, 0.0], [-0.1881, 0.04675, 0.0]])
SIDE = np.array([-1.0, 1.0, -1.0, 1.0])  # -1 right, +1 left
L_HIP, L_THIGH, L_CALF = 0.08, 0.213, 0.213
FOOT_R = 0.02
TORQUE_LIMIT = np.array([23.7, 23.7, 35.55] * 4)
CONTACT_N = 1.0


def leg_ik(p: np.ndarray, side: float) -> np.ndarray:
    """Joint angles (hip, thigh, calf) that put the foot centre at `p` (hip-joint frame,
    trunk axes). Out of reach, the knee straightens and the leg points at `p`."""
    px, py, pz = p
    r2 = px * px + py * py + pz * pz
    d2 = max(r2 - L_HIP * L_HIP, 1e-6)
    d = math.sqrt(d2)
    c3 = (d * d - L_THIGH ** 2 - L_CALF ** 2) / (2 * L_THIGH * L_CALF)
    q3 = -math.acos(min(max(c3, -1.0), 1.0))
    zp = -math.sqrt(max(py * py + pz * pz - L_HIP * L_HIP, 1e-9))
    q1 = math.atan2(pz, py) - math.atan2(zp, side * L_HIP)
    a, b = L_THIGH + L_CALF * math.cos(q3), L_CALF * math.sin(q3)
    q2 = math.atan2(-px, -zp) - math.atan2(b, a)
    return np.array([q1, q2, q3])


def swing_path(p0, p1, height, s, duration):
    """Cubic (smooth-step) path from p0 to p1 in the plane, up `height` above the higher end
    and down in z; s in 0..1. Returns (position, velocity)."""
    s = min(max(s, 0.0), 1.0)
    bez = s * s * (3 - 2 * s)
    dbez = 6 * s * (1 - s)
    p = p0 + (p1 - p0) * bez
    v = (p1 - p0) * dbez / duration
    top = max(p0[2], p1[2]) + height
    if s < 0.5:
        u = 2 * s
        p[2] = p0[2] + (top - p0[2]) * u * u * (3 - 2 * u)
        v[2] = (top - p0[2]) * 6 * u * (1 - u) * 2 / duration
    else:
        u = 2 * s - 1
        p[2] = top + (p1[2] - top) * u * u * (3 - 2 * u)
        v[2] = (p1[2] - top) * 6 * u * (1 - u) * 2 / duration
    return p, v


def rpy_from_mat(r: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles (roll, pitch, yaw) of a rotation matrix."""
    pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    return np.array([math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])])


@dataclass
class Ground:
    """A ground geom of class "ground": a box patch [x0, x1] x [y0, y1] with friction `mu`
    (the floor plane under everything has `floor_mu`)."""
    x0: float
    x1: float
    mu: float
    y0: float = -2.0
    y1: float = 2.0
    rgba: Sequence[float] = (0.55, 0.65, 0.85, 1.0)
    name: str = "patch"


def build_model(floor_mu: float = 1.0, patches: Sequence[Ground] = ()) -> mujoco.MjModel:
    """The Go1 on a floor of friction `floor_mu` with the given patches (1 mm thick boxes,
    top at z = 0 + 1 mm; each its own friction)."""
    spec = mujoco.MjSpec.from_file(MODEL_PATH)
    floor = spec.geom("floor")
    floor.friction = [floor_mu, 0.005, 0.0001]
    for i, g in enumerate(patches):
        spec.worldbody.add_geom(
            name=f"{g.name}{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(g.x1 - g.x0) / 2, (g.y1 - g.y0) / 2, 0.0005],
            pos=[(g.x0 + g.x1) / 2, (g.y0 + g.y1) / 2, 0.0005],
            friction=[g.mu, 0.005, 0.0001], priority=1, contype=1, conaffinity=1,
            condim=3, rgba=list(g.rgba))
    return spec.compile()


@dataclass
class Gains:
    """Controller settings (paper Table II's MPC and trot; own swing and loop gains)."""
    freq: float = 2.75           # trot, Hz
    duty: float = 0.5
    swing_height: float = 0.10   # m
    height: float = 0.32         # CoM reference, m
    mpc_period: float = 0.01     # s between MPC solves
    kp: float = 80.0             # swing joint PD, N m / rad
    kd: float = 2.0              # N m s / rad
    raibert_k: float = 0.03      # s
    raibert_clamp: float = 0.1   # m
    stand_s: float = 0.5         # standing before the trot starts, s
    ramp_s: float = 0.5          # command ramp after the trot starts, s
    stance_bias: bool = True     # add MuJoCo's bias forces (leg gravity, Coriolis) to stance legs


@dataclass
class Command:
    """The task: forward / sideways velocity (m/s, heading frame) and yaw rate (rad/s) as
    functions of time since the trot started."""
    vx: Callable[[float], float] = lambda t: 0.5
    vy: Callable[[float], float] = lambda t: 0.0
    yaw_rate: Callable[[float], float] = lambda t: 0.0


#: The MPC's state weights here: paper Table II except roll and pitch, 10 instead of 0.2.
#: With 0.2 the MPC's pitch stiffness is about 2.3 N m/rad (measured: 0.70 N m asked at
#: 0.3 rad), and the articulated Go1's unmodelled moments (legs, foot offsets) left the trunk
#: 0.30 rad nose-down at 0.5 m/s; with 10 it trots at 0.08 rad (docs/quadruped_mujoco.md).
MUJOCO_WEIGHTS = [10.0, 10.0, 0.0, 0.0, 0.0, 50.0, 0.2, 0.2, 1.0, 10.0, 5.0, 0.0, 0.0]


def default_mpc() -> QuadrupedMpc:
    """The crate's MPC with its nominal model (12 kg, diag(0.081, 0.268, 0.302) kg m^2) and
    MUJOCO_WEIGHTS."""
    return QuadrupedMpc(state_weights=MUJOCO_WEIGHTS)


class Go1:
    """Simulator + controller. `mu_fn(t, feet_xy) -> (4,)` gives the friction the MPC assumes
    per foot (a constant for fixed-μ controllers, the ground's true μ for the oracle, the
    network's estimate for the estimated controller)."""

    def __init__(self, model: mujoco.MjModel, gains: Gains = Gains(), mpc: Optional[QuadrupedMpc] = None,
                 trot: bool = True):
        self.m = model
        self.d = mujoco.MjData(model)
        self.g = gains
        self.mpc = mpc or default_mpc()
        self.trot = trot
        self.trunk = model.body("trunk").id
        self.sites = [model.site(f"{n}_foot").id for n in LEGS]
        self.foot_geoms = [model.geom(f"{n}_foot").id for n in LEGS]
        self.foot_bodies = [model.body(f"{n}_foot").id for n in LEGS]
        self.ground_geoms = {i for i in range(model.ngeom) if model.geom_bodyid[i] == 0}
        self.period = 1.0 / gains.freq
        self.offsets = np.array([0.0, 0.5, 0.5, 0.0])
        self.forces = np.zeros((4, 3))
        self.last_solve = -1e9
        self.last_stance = None
        self.swing_from = np.zeros((4, 3))
        self.solves: List[Dict] = []
        self.t = 0.0
        self._jac = np.zeros((3, model.nv))
        self.reset()

    # -- state -----------------------------------------------------------------------------
    def reset(self, x: float = 0.0, y: float = 0.0):
        mujoco.mj_resetData(self.m, self.d)
        base_z = self.g.height + 0.023  # CoM sits about 2.3 cm below the trunk origin
        self.d.qpos[:3] = [x, y, base_z]
        self.d.qpos[3:7] = [1, 0, 0, 0]
        for leg in range(4):
            foot = HIPS[leg] + np.array([0.0, SIDE[leg] * L_HIP, -(base_z - FOOT_R)])
            self.d.qpos[7 + 3 * leg:10 + 3 * leg] = leg_ik(foot - HIPS[leg], SIDE[leg])
        mujoco.mj_forward(self.m, self.d)
        self.t = 0.0
        self.mpc.reset()
        self.last_solve = -1e9
        self.last_stance = None
        self.swing_from = self.feet_world().copy()

    def feet_world(self) -> np.ndarray:
        return np.array([self.d.site_xpos[s] for s in self.sites])

    def body_state(self):
        d = self.d
        mujoco.mj_subtreeVel(self.m, d)
        com = d.subtree_com[self.trunk].copy()
        vel = d.subtree_linvel[self.trunk].copy()
        r = d.xmat[self.trunk].reshape(3, 3)
        rpy = rpy_from_mat(r)
        omega = r @ d.qvel[3:6]  # the free joint's angular velocity is in the trunk frame
        return com, rpy, vel, omega, r

    def contacts(self):
        """Per foot: in contact (normal force > CONTACT_N), normal force, tangential force,
        contact-point slip speed (m/s, the foot material point's horizontal velocity)."""
        d, m = self.d, self.m
        touch = np.zeros(4, bool)
        fn = np.zeros(4)
        ft = np.zeros(4)
        slip = np.zeros(4)
        f6 = np.zeros(6)
        v6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = c.geom1, c.geom2
            for leg, fg in enumerate(self.foot_geoms):
                if (g1 == fg and g2 in self.ground_geoms) or (g2 == fg and g1 in self.ground_geoms):
                    mujoco.mj_contactForce(m, d, i, f6)
                    if f6[0] > CONTACT_N:
                        touch[leg] = True
                        fn[leg] += f6[0]
                        ft[leg] += math.hypot(f6[1], f6[2])
                        b = self.foot_bodies[leg]
                        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, v6, 0)
                        w, v = v6[:3], v6[3:]
                        rp = c.pos - d.xpos[b]
                        vp = v + np.cross(w, rp)
                        slip[leg] = math.hypot(vp[0], vp[1])
        return touch, fn, ft, slip

    # -- gait ------------------------------------------------------------------------------
    def phase(self, t: float, leg: int):
        """(scheduled stance, progress 0..1, time left) of `leg` at time t."""
        if not self.trot or t < self.g.stand_s:
            return True, 0.0, self.g.stand_s - t + self.period * self.g.duty
        ph = ((t - self.g.stand_s) / self.period + 1.0 - self.offsets[leg]) % 1.0
        if ph < self.g.duty:
            return True, ph / self.g.duty, (self.g.duty - ph) * self.period
        return False, (ph - self.g.duty) / (1 - self.g.duty), (1.0 - ph) * self.period

    def command(self, cmd: Command, t: float):
        if not self.trot or t < self.g.stand_s:
            return 0.0, 0.0, 0.0
        tt = t - self.g.stand_s
        ramp = min(1.0, tt / self.g.ramp_s) if self.g.ramp_s > 0 else 1.0
        return cmd.vx(tt) * ramp, cmd.vy(tt) * ramp, cmd.yaw_rate(tt) * ramp

    # -- one control step ------------------------------------------------------------------
    def step(self, cmd: Command, mu_fn, push: Optional[np.ndarray] = None) -> Dict:
        m, d, g = self.m, self.d, self.g
        t = self.t
        com, rpy, vel, omega, rot = self.body_state()
        feet = self.feet_world()
        touch, fn, ft, slip = self.contacts()
        sched = [self.phase(t, leg) for leg in range(4)]
        stance = np.array([s[0] and touch[leg] for leg, s in enumerate(sched)])
        for leg in range(4):
            if self.last_stance is not None and self.last_stance[leg] and not sched[leg][0]:
                self.swing_from[leg] = feet[leg]
        vx, vy, wz = self.command(cmd, t)
        yaw = rpy[2]
        cy, sy = math.cos(yaw), math.sin(yaw)
        v_des = np.array([cy * vx - sy * vy, sy * vx + cy * vy, 0.0])
        base = d.xpos[self.trunk]
        stance_s = self.period * g.duty

        def foothold(leg, remaining):
            shoulder = base + rot @ (HIPS[leg] + np.array([0.0, SIDE[leg] * L_HIP, 0.0]))
            v = np.array([vel[0], vel[1], 0.0])
            corr = np.clip((v - v_des) * g.raibert_k, -g.raibert_clamp, g.raibert_clamp)
            p = shoulder + v * remaining + v * 0.5 * stance_s + corr
            # yaw: the shoulder turns with the body during the remaining time
            return np.array([p[0], p[1], FOOT_R])

        mu = np.asarray(mu_fn(t, feet[:, :2]), float).reshape(-1)
        if mu.size == 1:
            mu = np.repeat(mu, 4)
        changed = self.last_stance is None or (stance != self.last_stance).any()
        solved = None
        if changed or t - self.last_solve >= g.mpc_period - 1e-9:
            h, dt = self.mpc.horizon, self.mpc.dt
            sch = [stance.copy()]
            for k in range(1, h):
                tk = t + (k + 0.5) * dt
                sch.append([self.phase(tk, leg)[0] for leg in range(4)])
            model_feet = np.array([
                feet[leg] if stance[leg] else foothold(leg, max(sched[leg][2], 0.0))
                for leg in range(4)]) - com
            res = self.mpc.solve(com, rpy, vel, omega, model_feet, np.array(sch, bool), mu,
                                 vel_x=vx, vel_y=vy, yaw_rate=wz, height=g.height)
            self.forces = res["forces"].copy()
            self.last_solve = t
            solved = res
        self.last_stance = stance.copy()

        tau = np.zeros(12)
        bias = d.qfrc_bias[6:]
        jac = self._jac
        for leg in range(4):
            dofs = slice(6 + 3 * leg, 9 + 3 * leg)
            if stance[leg]:
                # The force acts where the sphere touches the ground, not at its centre: the
                # Jacobian of that point (the centre's would turn part of fz into fx through
                # the 2 cm offset and the leg's rotation).
                mujoco.mj_jac(m, d, jac, None, feet[leg] - np.array([0.0, 0.0, FOOT_R]),
                              self.foot_bodies[leg])
            else:
                mujoco.mj_jacSite(m, d, jac, None, self.sites[leg])
            j = jac[:, dofs]
            if stance[leg]:
                tau[3 * leg:3 * leg + 3] = j.T @ (-self.forces[leg])
                if g.stance_bias:
                    tau[3 * leg:3 * leg + 3] += bias[3 * leg:3 * leg + 3]
            else:
                st, prog, remaining = sched[leg]
                if st:  # scheduled stance, no contact yet: reach down where it should land
                    p_des = self.swing_from[leg].copy() if not self.trot or t < g.stand_s else foothold(leg, 0.0)
                    p_des[2] = FOOT_R - 0.02
                    v_des_foot = np.array([0.0, 0.0, -0.2])
                else:
                    to = foothold(leg, remaining)
                    p_des, v_des_foot = swing_path(self.swing_from[leg].copy(), to, g.swing_height,
                                                   prog, self.period * (1 - g.duty))
                p_rel = rot.T @ (p_des - base) - HIPS[leg]
                q_des = leg_ik(p_rel, SIDE[leg])
                v_rel = v_des_foot - vel - np.cross(omega, feet[leg] - com)
                qd_des = np.linalg.solve(j + 1e-4 * np.eye(3), v_rel) if abs(np.linalg.det(j)) > 1e-6 else np.zeros(3)
                q = d.qpos[7 + 3 * leg:10 + 3 * leg]
                qd = d.qvel[6 + 3 * leg:9 + 3 * leg]
                tau[3 * leg:3 * leg + 3] = g.kp * (q_des - q) + g.kd * (qd_des - qd) + bias[3 * leg:3 * leg + 3]
        tau_raw = tau.copy()
        tau = np.clip(tau, -TORQUE_LIMIT, TORQUE_LIMIT)
        d.ctrl[:] = tau
        if push is not None:
            d.xfrc_applied[self.trunk, :3] = push
        else:
            d.xfrc_applied[self.trunk, :3] = 0.0
        mujoco.mj_step(m, d)
        self.t += m.opt.timestep
        return dict(t=t, com=com, rpy=rpy, vel=vel, omega=omega, feet=feet, touch=touch,
                    stance=stance, fn=fn, ft=ft, slip=slip, tau=tau, tau_raw=tau_raw,
                    forces=self.forces.copy(), mu=mu, cmd=(vx, vy, wz), solved=solved)
