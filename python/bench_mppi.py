"""Peer benchmark: pytorch_mppi's SMPPI on rsnet's planner benchmark problem (CPU).

Same problem as `rsnet bench planner`: unicycle, K=1024 samples, T=100 steps of 0.05 s,
|v| <= 2 m/s, |w| <= 3 rad/s, 400x400 grid at 0.05 m with 1-m tiles of cost
((ix//20 + iy//20) % 4) * 60 read per step (cost per metre, w_terrain = 8), running goal
distance (w_goal = 1) and terminal distance (w_terminal = 4), action-smoothness weight 1,
lambda = 1, derivative noise sigma (2, 3); start (2, 2, 0), goal (18, 18). Prints JSON last.

    pip install pytorch-mppi
    python python/bench_mppi.py [--iters 50] [--samples 1024] [--horizon 100] [--threads N]
"""
import argparse
import json
import time

import torch
from pytorch_mppi import mppi


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iters", type=int, default=50)
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--horizon", type=int, default=100)
    ap.add_argument("--threads", type=int, default=0,
                    help="torch intra-op threads (0: torch's default)")
    a = ap.parse_args()
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    dt, res, n = 0.05, 0.05, 400
    iy, ix = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
    grid = (((ix // 20 + iy // 20) % 4) * 60).to(torch.float32).flatten()  # [iy * n + ix]
    per_m = 8.0 * grid / 252.0  # w_terrain * c / 252 per metre driven
    goal = torch.tensor([18.0, 18.0])

    def dynamics(s, u):
        x, y, th = s[:, 0], s[:, 1], s[:, 2]
        v, w = u[:, 0], u[:, 1]
        return torch.stack((x + v * torch.cos(th) * dt, y + v * torch.sin(th) * dt, th + w * dt), dim=1)

    def running_cost(s, u):
        fx = torch.floor(s[:, 0] / res)
        fy = torch.floor(s[:, 1] / res)
        inside = (fx >= 0) & (fy >= 0) & (fx < n) & (fy < n)
        idx = (fy.clamp(0, n - 1) * n + fx.clamp(0, n - 1)).long()
        terrain = torch.where(inside, per_m[idx] * u[:, 0].abs() * dt, torch.full_like(fx, 1000.0))
        d = torch.linalg.norm(s[:, :2] - goal, dim=1)
        return terrain + 1.0 * d * dt

    def terminal_cost(states, actions):
        return 4.0 * torch.linalg.norm(states[..., -1, :2] - goal, dim=-1).squeeze(0)

    umin, umax = torch.tensor([-2.0, -3.0]), torch.tensor([2.0, 3.0])
    ctrl = mppi.SMPPI(
        dynamics, running_cost, 3, torch.diag(torch.tensor([2.0, 3.0]) ** 2),
        num_samples=a.samples, horizon=a.horizon, lambda_=1.0, device="cpu",
        terminal_state_cost=terminal_cost,
        u_min=torch.tensor([-2.0 / dt, -3.0 / dt]), u_max=torch.tensor([2.0 / dt, 3.0 / dt]),
        action_min=umin, action_max=umax, w_action_seq_cost=1.0, delta_t=dt,
    )
    state = torch.tensor([2.0, 2.0, 0.0])
    for _ in range(5):
        ctrl.command(state)
    t0 = time.perf_counter()
    for _ in range(a.iters):
        ctrl.command(state)
    ms = (time.perf_counter() - t0) * 1e3 / a.iters
    print(json.dumps({"what": "planner", "impl": "pytorch_mppi-smppi", "torch": torch.__version__,
                      "threads": torch.get_num_threads(), "samples": a.samples,
                      "horizon": a.horizon, "ms_per_cycle": ms}))


if __name__ == "__main__":
    main()
