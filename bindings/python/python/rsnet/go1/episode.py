"""Episodes of the MuJoCo Go1: tasks (ground, command, push), the controllers compared
(fixed μ, the network's μ̂ or μ_lo, the oracle) and the metrics.

Metrics (own definitions, as SPEC §4 states the paper's only in words):

- success: the whole-body CoM stays above 0.25 m for the whole episode;
- slippage: mean over foot-ground contacts and time of |f_t| / f_n of MuJoCo's contact forces;
- foot slip: the contact points' horizontal speed integrated over the time each foot touches
  the ground (m), and that per metre the CoM walked (m/m);
- tracking: sum over control steps of (x - x_ref)' Q (x - x_ref) dt with Q the paper's weights
  (roll, pitch 0.2; z 50 about 0.32 m; ωx, ωy, ωz 0.2, 0.2, 1; vx 10, vy 5 about the command);
- effort: sum over steps of Σ‖f_i‖² dt of the forces the MPC asked for (N² s);
- both costs are reported normalised by the oracle's on the same episode;
- cone: the largest |f_t| - μ f_z over every force of every solved plan (N; ≤ 0 inside).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from .sim import Command, Gains, Go1, Ground, build_model

Q_EVAL = np.array([0.2, 0.2, 50.0, 0.2, 0.2, 1.0, 10.0, 5.0])  # roll, pitch, z, ωx, ωy, ωz, vx, vy
MU_MIN = 0.05  # the paper's lowest μ; an estimate below it (μ_lo can be 0) is raised to it


@dataclass
class Region:
    """A stretch of ground: [x0, x1) with true friction `mu`; `estimate` is what the
    network says about it (μ̂ or μ_lo, already reduced over the patches in view)."""
    x0: float
    x1: float
    mu: float
    estimate: float = float("nan")
    estimate_lo: float = float("nan")
    name: str = ""


@dataclass
class Task:
    """Ground (regions along x; the first one's μ is the floor's), command and a push."""
    name: str
    regions: List[Region]
    duration: float = 4.0
    command: Command = field(default_factory=Command)
    push: Optional[tuple] = None  # (t0, t1, (fx, fy, fz)) on the trunk, N
    view_ahead: float = 1.0  # m ahead of the CoM the estimated controller looks

    def floor(self) -> Region:
        return self.regions[0]

    def region_at(self, x: float) -> Region:
        for r in self.regions[1:]:
            if r.x0 <= x < r.x1:
                return r
        return self.regions[0]

    def true_mu(self, feet_xy: np.ndarray) -> np.ndarray:
        return np.array([self.region_at(p[0]).mu for p in feet_xy])

    def model(self):
        patches = [Ground(r.x0, r.x1, r.mu, name=r.name or "patch") for r in self.regions[1:]]
        return build_model(self.regions[0].mu, patches)

    def in_view(self, x_from: float, x_to: float) -> List[Region]:
        out = [r for r in self.regions[1:] if r.x1 > x_from and r.x0 < x_to]
        covered = sum(min(r.x1, x_to) - max(r.x0, x_from) for r in out)
        if covered < (x_to - x_from) - 1e-9:
            out.append(self.regions[0])
        return out


def controller_mu(name: str, task: Task) -> Callable:
    """The μ_fn(t, feet_xy, com) of a controller: "fixed:0.5", "oracle" (the true μ under
    each foot), "estimated" / "estimated_lo" (the minimum of the network's μ̂ / μ_lo over
    the ground regions from 0.1 m behind the CoM to `view_ahead` ahead: the paper's rule of
    the minimum over the patches in view)."""
    if name.startswith("fixed:"):
        mu = float(name.split(":", 1)[1])
        return lambda t, feet, com: mu
    if name == "oracle":
        return lambda t, feet, com: task.true_mu(feet)
    if name in ("estimated", "estimated_lo"):
        attr = "estimate" if name == "estimated" else "estimate_lo"

        def est(t, feet, com):
            regs = task.in_view(min(com[0], feet[:, 0].min()) - 0.1, com[0] + task.view_ahead)
            return max(MU_MIN, min(getattr(r, attr) for r in regs))
        return est
    raise ValueError(f"unknown controller {name!r}")


@dataclass
class EpisodeResult:
    controller: str
    task: str
    success: bool
    min_com_z: float
    distance: float
    slippage: float
    slip_m: float
    slip_per_m: float
    tracking: float
    effort: float
    torque_effort: float
    max_torque_ratio: float  # max |tau| / limit of what was applied (≤ 1: clipped)
    clipped_frac: float      # fraction of steps where some torque hit its limit
    cone_violation: float    # max |f_t| - mu f_z over all solved forces, N
    solves: int
    failed_solves: int
    wall_s: float
    sim_s: float
    frames: int = 0          # camera frames mapped (camera controllers)
    camera_s: float = 0.0    # wall time spent rendering and mapping them
    trace: Optional[Dict[str, np.ndarray]] = None

    def row(self) -> Dict:
        d = {k: v for k, v in self.__dict__.items() if k != "trace"}
        return d


def run_episode(task: Task, controller: str, gains: Gains = Gains(), trace: bool = False,
                stop_on_fall: bool = True, fall_z: float = 0.25, data_dir: Optional[str] = None,
                camera_hz: float = 2.0, seed: int = 0, engine=None) -> EpisodeResult:
    """Walks `task` with `controller` (see controller_mu; "camera" / "camera_lo": the
    trunk camera's frames through rsnet.map_image, ground textured with `data_dir`'s class
    images, Region.name being the class)."""
    from .sim import TORQUE_LIMIT

    t0 = time.perf_counter()
    cam = None
    if controller in ("camera", "camera_lo"):
        from .camera import CameraEstimator, textured_model

        if data_dir is None:
            raise ValueError("the camera controllers need data_dir (the class images)")
        model = textured_model(task, data_dir, np.random.default_rng(seed))
        cam = CameraEstimator(model, engine=engine, hz=camera_hz, view_ahead=task.view_ahead)
        lo = controller == "camera_lo"

        def mu_fn(t, feet, com):
            m = cam.estimate(min(feet[:, 0].min(), com[0]) - 0.05, com[0] + task.view_ahead, lo)
            return max(MU_MIN, m if m is not None else MU_MIN)
    else:
        model = task.model()
        mu_fn = controller_mu(controller, task)
    robot = Go1(model, gains)
    dt = model.opt.timestep
    n = int(round(task.duration / dt))
    min_z = math.inf
    ratios = []
    slip = 0.0
    tracking = effort = teffort = 0.0
    max_ratio = 0.0
    clipped = 0
    cone = -math.inf
    solves = failed = 0
    x_start = None
    tr = {k: [] for k in ("t", "com_z", "vx", "slip", "mu_ctrl", "mu_true", "x")} if trace else None
    current_mu = [None]

    def fn(t, feet, com_now=None):
        return mu_fn(t, feet, robot_com[0])

    robot_com = [robot.body_state()[0]]
    steps = 0
    for k in range(n):
        robot_com[0] = robot.d.subtree_com[robot.trunk].copy()
        push = None
        if task.push is not None and task.push[0] <= robot.t < task.push[1]:
            push = np.asarray(task.push[2], float)
        if cam is not None:
            cam.update(robot.d, robot.t)
        r = robot.step(task.command, fn, push=push)
        steps += 1
        com = r["com"]
        if x_start is None:
            x_start = com[0]
        min_z = min(min_z, com[2])
        touch, fn_, ft_ = r["touch"], r["fn"], r["ft"]
        for leg in range(4):
            if touch[leg]:
                ratios.append(ft_[leg] / fn_[leg])
                slip += r["slip"][leg] * dt
        tau = r["tau"]
        max_ratio = max(max_ratio, float(np.max(np.abs(tau) / TORQUE_LIMIT)))
        if np.any(np.abs(r["tau_raw"]) >= TORQUE_LIMIT):
            clipped += 1
        walking = r["t"] >= gains.stand_s
        vx, vy, wz = r["cmd"]
        yaw = r["rpy"][2]
        c, s = math.cos(yaw), math.sin(yaw)
        err = np.array([
            r["rpy"][0], r["rpy"][1], com[2] - gains.height,
            r["omega"][0], r["omega"][1], r["omega"][2] - wz,
            r["vel"][0] - (c * vx - s * vy), r["vel"][1] - (s * vx + c * vy)])
        if walking:
            tracking += float(err @ (Q_EVAL * err)) * dt
            effort += float(np.sum(r["forces"][r["stance"]] ** 2)) * dt
            teffort += float(np.sum(tau ** 2)) * dt
        sol = r["solved"]
        if sol is not None:
            solves += 1
            if not sol["solved"]:
                failed += 1
            else:
                plan = sol["plan"]
                mu = r["mu"]
                viol = np.hypot(plan[..., 0], plan[..., 1]) - mu[None, :] * plan[..., 2]
                active = np.abs(plan).sum(-1) > 0
                if active.any():
                    cone = max(cone, float(viol[active].max()))
        if tr is not None:
            tr["t"].append(r["t"])
            tr["com_z"].append(com[2])
            tr["vx"].append(r["vel"][0])
            tr["slip"].append(slip)
            tr["mu_ctrl"].append(float(np.min(r["mu"])))
            tr["mu_true"].append(float(np.min(task.true_mu(r["feet"][:, :2]))))
            tr["x"].append(com[0])
        if stop_on_fall and com[2] < fall_z - 0.05:
            break
    frames = camera_s = 0
    if cam is not None:
        frames, camera_s = cam.frames, cam.render_s + cam.map_s
        cam.close()
    com_end = robot.d.subtree_com[robot.trunk]
    distance = float(max(com_end[0] - (x_start or 0.0), 0.0))
    return EpisodeResult(
        controller=controller, task=task.name, success=bool(min_z > fall_z), min_com_z=float(min_z),
        distance=distance, slippage=float(np.mean(ratios)) if ratios else float("nan"),
        slip_m=float(slip), slip_per_m=float(slip / max(distance, 0.1)),
        tracking=tracking, effort=effort, torque_effort=teffort,
        max_torque_ratio=max_ratio, clipped_frac=clipped / max(steps, 1),
        cone_violation=cone, solves=solves, failed_solves=failed,
        wall_s=time.perf_counter() - t0, sim_s=steps * dt, frames=frames, camera_s=camera_s,
        trace={k: np.asarray(v) for k, v in tr.items()} if tr is not None else None)
