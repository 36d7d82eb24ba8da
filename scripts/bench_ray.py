#!/usr/bin/env python3
"""Throughput of examples/ray_batch.py against Engine.infer alone, in one run (BENCHMARKS.md,
"Ray Data batch inference"):

- ``Engine.infer`` alone: one engine, RAYON_NUM_THREADS = the cores, the images decoded
  first, batches of --batch-size, timed after a warm-up batch;
- the example on a local Ray instance with 1 worker x cores threads and cores workers x 1
  thread (threads x workers = cores), engine and actor start-up included, Ray's own start
  not (the example's "in N s" covers the write only);
- the same job, unchanged, on a two-node Ray cluster on this machine
  (``ray.cluster_utils.Cluster``: a head and a second node, each with cores/2 CPUs), joined
  through RAY_ADDRESS, with its default workers and threads (one worker per node).

    python scripts/bench_ray.py [--copies 8] [--batch-size 32] [--rounds 1]

Prints a Markdown table; each row gives the load average before it ran.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SUBSET = REPO / "data" / "test_subset" / "img"

ENGINE_ALONE = r"""
import sys, time, glob, numpy as np, rsnet
paths = sorted(glob.glob(sys.argv[1] + "/*.png")); b = int(sys.argv[2])
imgs = [rsnet.read_image(p) for p in paths]
e = rsnet.Engine(backend="cpu")
e.infer(imgs[:b], batch_size=b)  # warm-up: the thread pool and buffers
t0 = time.perf_counter()
for i in range(0, len(imgs), b):
    e.infer(imgs[i:i + b], batch_size=b)
print(len(imgs) / (time.perf_counter() - t0))
"""


def load():
    return os.getloadavg()[0]


def engine_alone(d, batch, threads):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    out = subprocess.run([sys.executable, "-c", ENGINE_ALONE, str(d), str(batch)], env=env,
                         capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def example(d, out, batch, extra, env=None):
    cmd = [sys.executable, str(REPO / "examples" / "ray_batch.py"), str(d), "-o", str(out),
           "--overwrite", "--backend", "cpu", "--batch-size", str(batch), *extra]
    e = dict(os.environ if env is None else env, RAY_ENABLE_UV_RUN_RUNTIME_ENV="0")
    p = subprocess.run(cmd, capture_output=True, text=True, env=e)
    line = [l for l in p.stderr.splitlines() if l.startswith("ray_batch: ")]
    if p.returncode != 0 or not line:
        sys.exit(f"bench_ray: {' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    m = re.search(r"\(([\d.]+) images/s, (\d+) workers x (\d+) threads", line[-1])
    return float(m.group(1)), int(m.group(2)), int(m.group(3))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--copies", type=int, default=8, help="copies of the 72 test patches")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--rounds", type=int, default=1)
    a = ap.parse_args()
    cores = os.cpu_count()
    work = Path(tempfile.mkdtemp(prefix="bench_ray_"))
    d = work / "img"
    d.mkdir()
    for k in range(a.copies):
        for p in sorted(SUBSET.glob("*.png")):
            shutil.copy(p, d / f"{k}_{p.name}")
    n = len(list(d.iterdir()))
    rows = []
    try:
        for r in range(a.rounds):
            l0 = load()
            base = engine_alone(d, a.batch_size, cores)
            rows.append((r, f"`Engine.infer` alone, {cores} threads", l0, base, base))
            for w, t in ((1, cores), (cores, 1)):
                l0 = load()
                ips, _, _ = example(d, work / "out", a.batch_size,
                                    ["--workers", str(w), "--threads", str(t)])
                rows.append((r, f"local Ray, {w} worker{'s' if w > 1 else ''} x {t} thread{'s' if t > 1 else ''}",
                             l0, ips, base))
            from ray.cluster_utils import Cluster

            cluster = Cluster(initialize_head=True,
                              head_node_args={"num_cpus": max(1, cores // 2), "include_dashboard": False})
            cluster.add_node(num_cpus=max(1, cores // 2))
            cluster.wait_for_nodes()
            try:
                env = dict(os.environ, RAY_ADDRESS=cluster.address)
                l0 = load()
                ips, w, t = example(d, work / "out", a.batch_size, [], env=env)
                rows.append((r, f"two Ray nodes of {max(1, cores // 2)} CPUs, defaults ({w} workers x {t} thread{'s' if t > 1 else ''})",
                             l0, ips, base))
            finally:
                cluster.shutdown()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"{n} images (the test subset x {a.copies}, 64x64 resized to 224²), batch {a.batch_size}, CPU backend, {cores} cores\n")
    print("| round | run | load avg before | images/s | vs `Engine.infer` alone (same round) |")
    print("|---|---|---|---|---|")
    for r, what, l0, ips, base in rows:
        print(f"| {r + 1} | {what} | {l0:.1f} | {ips:.1f} | {ips / base:.2f} |")


if __name__ == "__main__":
    main()
