"""The Monte Carlo over terrain classes and the slippery track, with their tables.

Where μ̂ comes from: the bundled network (``rsnet.Engine``) on patch images of
``data/test_subset`` (8 per class; the 6 trained classes' rows are validation rows, which
training monitored but did not fit; concrete, gravel and mulch are held-out classes the
network never saw). The camera is *not* in the loop here: each episode draws
``patches_in_view`` patch images of its class as what the camera would see, and the
estimated controller takes the minimum μ̂ (or μ_lo) over them (the paper's rule).

μ_true of an episode is drawn uniformly from [0.6, 1.1] × the class's label (clamped to
the paper's [0.05, 1.0]): an interval whose mean, 0.85 × label, is below the label the
network was trained to output (real surfaces are often dustier or wetter than their
table value), so μ̂ ≈ label overestimates μ_true in most episodes.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

from .episode import MU_MIN, Region, Task, run_episode
from .sim import Gains

CONTROLLERS = ("fixed:0.2", "fixed:0.35", "fixed:0.5", "estimated", "estimated_lo", "oracle")
MU_TRUE_INTERVAL = (0.6, 1.1)


def load_estimates(data_dir: str, backend: str = "cpu") -> Dict[str, List[Dict]]:
    """Per class: one dict per patch image {file, mu_label, mu_hat, mu_lo}, from the
    bundled network on the images listed in data_dir/index.csv."""
    from .. import Engine, read_image

    rows = list(csv.DictReader(open(os.path.join(data_dir, "index.csv"))))
    rows = [r for r in rows if r.get("mu")]
    images = [read_image(os.path.join(data_dir, r["file"])) for r in rows]
    out = Engine(backend=backend).infer(images)
    lo = out.get("friction_lo")
    per: Dict[str, List[Dict]] = {}
    for i, r in enumerate(rows):
        per.setdefault(r["class"], []).append(dict(
            file=r["file"], split=r.get("split", ""), mu_label=float(r["mu"]),
            mu_hat=float(out["friction"][i]),
            mu_lo=float(lo[i]) if lo is not None else float("nan")))
    return per


def wilson(k: int, n: int, z: float = 1.96):
    """95 % Wilson interval of a proportion, in %."""
    if n == 0:
        return (float("nan"),) * 2
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, 100 * (c - h)), min(100.0, 100 * (c + h)))


def mean_ci(v: Sequence[float]):
    v = np.asarray([x for x in v if np.isfinite(x)], float)
    if v.size == 0:
        return float("nan"), float("nan")
    h = 1.96 * v.std(ddof=1) / math.sqrt(v.size) if v.size > 1 else float("nan")
    return float(v.mean()), float(h)


def monte_carlo(estimates: Dict[str, List[Dict]], episodes: int, seed: int = 0,
                controllers: Sequence[str] = CONTROLLERS, duration: float = 4.0,
                patches_in_view: int = 4, classes: Optional[Sequence[str]] = None,
                progress=None) -> List[Dict]:
    """`episodes` episodes, each walked by every controller; one row per (episode,
    controller) with the episode's class, μ_true, μ̂, μ_lo and the metrics."""
    rng = np.random.default_rng(seed)
    names = sorted(classes or estimates)
    rows = []
    for e in range(episodes):
        cls = names[rng.integers(len(names))]
        patches = estimates[cls]
        label = patches[0]["mu_label"]
        mu_true = float(np.clip(label * rng.uniform(*MU_TRUE_INTERVAL), 0.05, 1.0))
        pick = rng.choice(len(patches), size=min(patches_in_view, len(patches)), replace=False)
        mu_hat = min(patches[i]["mu_hat"] for i in pick)
        mu_lo = min(patches[i]["mu_lo"] for i in pick)
        task = Task(f"mc:{cls}", [Region(-50, 50, mu_true, estimate=mu_hat, estimate_lo=mu_lo, name=cls)],
                    duration=duration)
        for c in controllers:
            r = run_episode(task, c)
            row = r.row()
            row.update(episode=e, cls=cls, mu_true=mu_true, mu_hat=mu_hat, mu_lo=mu_lo,
                       patches=[patches[i]["file"] for i in pick])
            rows.append(row)
            if progress:
                progress(row)
    normalise(rows)
    return rows


def normalise(rows: List[Dict]):
    """tracking_norm / effort_norm: the episode's cost over the oracle's on that episode."""
    oracle = {(r["task"], r["episode"]): r for r in rows if r["controller"] == "oracle"}
    for r in rows:
        o = oracle.get((r["task"], r["episode"]))
        for k in ("tracking", "effort"):
            r[k + "_norm"] = (r[k] / o[k]) if o and o[k] > 0 else float("nan")


def summary(rows: List[Dict], by: str = "controller") -> List[Dict]:
    """One row per controller: success % with its 95 % interval, and mean ± 95 % half-width
    of slippage, slip per metre, tracking and effort over the oracle's."""
    out = []
    keys = []
    for r in rows:
        if r[by] not in keys:
            keys.append(r[by])
    for k in keys:
        rs = [r for r in rows if r[by] == k]
        n = len(rs)
        s = sum(r["success"] for r in rs)
        lo, hi = wilson(s, n)
        d = dict(name=k, n=n, success=100 * s / n, success_lo=lo, success_hi=hi)
        for m in ("slippage", "slip_per_m", "tracking_norm", "effort_norm", "max_torque_ratio",
                  "cone_violation", "wall_s"):
            d[m], d[m + "_ci"] = mean_ci([r[m] for r in rs])
        out.append(d)
    return out


def table(summ: List[Dict]) -> str:
    """A markdown table of `summary`'s rows."""
    lines = ["| controller | n | success % (95 % CI) | slippage |f_t|/f_n | foot slip m/m | tracking / oracle | effort / oracle |",
             "|---|---|---|---|---|---|---|"]
    for d in summ:
        lines.append(
            f"| {d['name']} | {d['n']} | {d['success']:.0f} ({d['success_lo']:.0f}–{d['success_hi']:.0f}) | "
            f"{d['slippage']:.3f} ± {d['slippage_ci']:.3f} | {d['slip_per_m']:.3f} ± {d['slip_per_m_ci']:.3f} | "
            f"{d['tracking_norm']:.2f} ± {d['tracking_norm_ci']:.2f} | {d['effort_norm']:.2f} ± {d['effort_norm_ci']:.2f} |")
    return "\n".join(lines)


def track_task(estimates: Dict[str, List[Dict]], rng: np.random.Generator, high: str = "asphalt",
               slick: str = "slick_plate", slick_x=(0.8, 1.4),
               patches_in_view: int = 4, mu_high: Optional[float] = None,
               mu_slick: Optional[float] = None, duration: float = 5.5) -> Task:
    """The paper's track: `high`-class ground, a `slick` section at x in slick_x (m), more
    `high` after it. True μ: drawn as in the Monte Carlo unless given. Estimates: minimum of
    μ̂ (μ_lo) over `patches_in_view` random patch images of each region's class."""
    def est(cls):
        p = estimates[cls]
        pick = rng.choice(len(p), size=min(patches_in_view, len(p)), replace=False)
        return (min(p[i]["mu_hat"] for i in pick), min(p[i]["mu_lo"] for i in pick),
                p[0]["mu_label"])

    h_hat, h_lo, h_label = est(high)
    s_hat, s_lo, s_label = est(slick)
    mu_h = mu_high if mu_high is not None else float(np.clip(h_label * rng.uniform(*MU_TRUE_INTERVAL), 0.05, 1))
    mu_s = mu_slick if mu_slick is not None else float(np.clip(s_label * rng.uniform(*MU_TRUE_INTERVAL), 0.05, 1))
    regions = [Region(-50, 50, mu_h, h_hat, h_lo, high),
               Region(slick_x[0], slick_x[1], mu_s, s_hat, s_lo, slick)]
    return Task("track", regions, duration=duration)


def crossed(row: Dict, task: Task) -> bool:
    """Crossed the slick section: never fell and walked past its far end plus a body length."""
    return bool(row["success"] and row["x_end"] > task.regions[1].x1 + 0.3)


def run_track(estimates, runs: int, seed: int = 0, controllers: Sequence[str] = CONTROLLERS,
              progress=None, trace: bool = False, data_dir: Optional[str] = None, **kw):
    """`runs` tracks (true μ and the patches in view drawn per run), each walked by every
    controller; "camera"/"camera_lo" texture the ground with `data_dir`'s images and map
    the trunk camera's frames (rsnet.go1.camera)."""
    rng = np.random.default_rng(seed)
    rows, traces = [], {}
    engine = None
    if any(c.startswith("camera") for c in controllers):
        from .. import Engine

        engine = Engine(backend="cpu")
    for e in range(runs):
        task = track_task(estimates, rng, **kw)
        for c in controllers:
            r = run_episode(task, c, trace=True, data_dir=data_dir, seed=seed * 1000 + e, engine=engine)
            row = r.row()
            row.update(episode=e, mu_true=task.regions[0].mu, mu_slick=task.regions[1].mu,
                       mu_hat=task.regions[0].estimate, mu_hat_slick=task.regions[1].estimate,
                       mu_lo_slick=task.regions[1].estimate_lo,
                       x_end=float(r.trace["x"][-1]))
            row["crossed"] = crossed(row, task)
            row["success"] = row["crossed"]
            rows.append(row)
            if trace and e == 0:
                traces[c] = r.trace
            if progress:
                progress(row)
    normalise(rows)
    return rows, traces
