"""python -m rsnet.go1 {stand,mc,track}: the MuJoCo Go1 experiments (docs/quadruped_mujoco.md).

  python -m rsnet.go1 stand                       # stand 1 s, trot 2 s at 0.5 m/s on mu 0.8
  python -m rsnet.go1 mc --episodes 100 --data data/test_subset --out out/go1_mc
  python -m rsnet.go1 track --runs 10 --data data/test_subset --out out/go1_track --camera
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np


def _cpu() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip() + f", {os.cpu_count()} cores"
    except OSError:
        pass
    return platform.processor()


def _write(out: str, name: str, rows, summ, table: str, args):
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, f"{name}.json"), "w") as f:
        json.dump(dict(command=" ".join(sys.argv), cpu=_cpu(), args=vars(args), summary=summ,
                       rows=rows), f, indent=1, default=float)
    with open(os.path.join(out, f"{name}.md"), "w") as f:
        f.write(f"`{' '.join(['python -m rsnet.go1'] + sys.argv[1:])}` ({_cpu()})\n\n{table}\n")


def plot_track(traces, path: str, title: str):
    """CoM height, forward velocity, cumulative foot slip and μ (controller's and true)
    over time, one line per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    for name, tr in traces.items():
        (line,) = ax[0].plot(tr["t"], tr["com_z"], label=name)
        ax[1].plot(tr["t"], tr["vx"], color=line.get_color())
        ax[2].plot(tr["t"], tr["slip"], color=line.get_color())
        ax[3].plot(tr["t"], tr["mu_ctrl"], color=line.get_color())
    first = next(iter(traces.values()))
    ax[3].plot(first["t"], first["mu_true"], "k--", label="true μ (lowest under a foot)")
    ax[0].axhline(0.25, color="r", lw=0.8, ls=":", label="success threshold 0.25 m")
    ax[0].set_ylabel("CoM height (m)")
    ax[1].set_ylabel("forward velocity (m/s)")
    ax[2].set_ylabel("foot slip, cumulative (m)")
    ax[3].set_ylabel("μ in the MPC's cone (min over feet)")
    ax[3].set_xlabel("time (s)")
    ax[0].legend(fontsize=8, loc="lower left")
    ax[3].legend(fontsize=8, loc="upper right")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m rsnet.go1", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("stand", help="stand 1 s then trot 2 s at 0.5 m/s")
    st.add_argument("--mu", type=float, default=0.8)
    for name in ("mc", "track"):
        p = sub.add_parser(name)
        p.add_argument("--data", default="data/test_subset", help="dataset with index.csv and img/")
        p.add_argument("--out", default=f"out/go1_{name}")
        p.add_argument("--seed", type=int, default=0)
        # (not imported from experiments: mujoco must not be imported before MUJOCO_GL is set)
        p.add_argument("--controllers", default="fixed:0.2,fixed:0.35,fixed:0.5,estimated,estimated_lo,oracle")
        p.add_argument("--patches-in-view", type=int, default=4)
    sub.choices["mc"].add_argument("--episodes", type=int, default=100)
    sub.choices["mc"].add_argument("--duration", type=float, default=4.0)
    sub.choices["mc"].add_argument("--classes", default=None,
                                   help="comma-separated classes to draw from (default: all in --data)")
    sub.choices["track"].add_argument("--runs", type=int, default=10)
    sub.choices["track"].add_argument(
        "--camera", action="store_true",
        help="also the camera controllers: ground textured with the class images, the trunk camera's "
             "frames through rsnet.map_image at 2 Hz (MUJOCO_GL=osmesa unless set)")
    args = ap.parse_args(argv)
    if getattr(args, "camera", False):
        # read when mujoco is imported: offscreen rendering without a display
        os.environ.setdefault("MUJOCO_GL", "osmesa")

    from . import experiments as X
    from .episode import Region, Task, run_episode
    from .sim import Command, Gains

    if args.cmd == "stand":
        g = Gains(stand_s=1.0)
        task = Task("stand_trot", [Region(-50, 50, args.mu)], duration=3.0)
        r = run_episode(task, "oracle", g)
        print(json.dumps({k: v for k, v in r.row().items()}, indent=1, default=float))
        return 0 if r.success else 1
    est = X.load_estimates(args.data)
    ctrls = args.controllers.split(",")
    t0 = time.time()

    def prog(row):
        print(f"[{time.time() - t0:6.0f} s] ep {row['episode']:3d} {row['task']:>18s} {row['controller']:>12s} "
              f"success {int(row['success'])} slip/m {row['slip_per_m']:.3f} wall {row['wall_s']:.1f} s",
              file=sys.stderr)

    if args.cmd == "mc":
        rows = X.monte_carlo(est, args.episodes, args.seed, ctrls, args.duration,
                             args.patches_in_view,
                             classes=args.classes.split(",") if args.classes else None,
                             progress=prog)
        summ = X.summary(rows)
        tab = X.table(summ)
        per_class = []
        for c in sorted({r["cls"] for r in rows}):
            for d in X.summary([r for r in rows if r["cls"] == c]):
                d["class"] = c
                per_class.append(d)
        tab += "\n\nPer class (success %):\n\n| class | " + " | ".join(ctrls) + " |\n|---|" + "---|" * len(ctrls) + "\n"
        for c in sorted({r["cls"] for r in rows}):
            ds = {d["name"]: d for d in per_class if d["class"] == c}
            n = ds[ctrls[0]]["n"]
            tab += f"| {c} (n={n}) | " + " | ".join(f"{ds[k]['success']:.0f}" for k in ctrls) + " |\n"
        _write(args.out, "mc", rows, summ, tab, args)
    else:
        if args.camera:
            ctrls = ctrls + ["camera", "camera_lo"]
        rows, traces = X.run_track(est, args.runs, args.seed, ctrls, progress=prog, trace=True,
                                   patches_in_view=args.patches_in_view, data_dir=args.data)
        summ = X.summary(rows)
        tab = X.table(summ).replace("success %", "crossed %")
        _write(args.out, "track", rows, summ, tab, args)
        r0 = [r for r in rows if r["episode"] == 0][0]
        plot_track(traces, os.path.join(args.out, "track.png"),
                   f"Slippery track (MuJoCo Go1, 0.5 m/s trot): μ_true {r0['mu_true']:.2f}, slick section "
                   f"x 0.8–1.4 m μ_true {r0['mu_slick']:.2f}; μ̂ {r0['mu_hat']:.2f} / {r0['mu_hat_slick']:.2f}")
    print(tab)
    return 0


if __name__ == "__main__":
    sys.exit(main())
