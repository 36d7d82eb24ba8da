#!/usr/bin/env bash
# Side-by-side planner benchmark: one Smooth-MPPI cycle, 1024 samples x 100 steps, on the
# same problem (unicycle, grid cost lookup, goal cost): pytorch_mppi's SMPPI (1 and 2 torch
# threads) and rsnet's CPU planner, alternating, in one run.
# Usage: scripts/bench_planner_vs_pytorch_mppi.sh [PYTHON]  (a python with torch + pytorch-mppi)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${1:-.venv/bin/python}
cargo build --release --quiet
for round in 1 2; do
  r=$(./target/release/rsnet bench planner --backend cpu --samples 1024 --horizon 100 --iters 1000 2>/dev/null | tail -1)
  t1=$("$PY" python/bench_mppi.py --iters 50 --threads 1 | tail -1)
  t2=$("$PY" python/bench_mppi.py --iters 20 --threads 2 | tail -1)
  python3 - "$r" "$t1" "$t2" <<'PY'
import json, sys
r, t1, t2 = (json.loads(a) for a in sys.argv[1:])
best = min(t1["ms_per_cycle"], t2["ms_per_cycle"])
print(json.dumps({"rsnet_cpu_ms": round(r["ms_per_cycle"], 3), "rsnet_cpu_median_ms": round(r["median_ms"], 3),
                  "pytorch_mppi_1thread_ms": round(t1["ms_per_cycle"], 2), "pytorch_mppi_2thread_ms": round(t2["ms_per_cycle"], 2),
                  "ratio_vs_best_pytorch_mppi": round(best / r["ms_per_cycle"], 1)}))
PY
done
