#!/usr/bin/env bash
# Side-by-side CPU benchmark of the spectral network: PyTorch CPU eager (all cores) and
# rsnet's CPU path, same machine, same run, alternating, at batch 16 and batch 1.
# Usage: scripts/bench_network_vs_torch.sh [PYTHON]   (PYTHON: a python with torch; default .venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${1:-.venv/bin/python}
cargo build --release --quiet
for batch in 16 1; do
  iters=$([ "$batch" = 1 ] && echo 20 || echo 5)
  for round in 1 2; do
    t=$("$PY" python/bench_torch.py --batch "$batch" --iters "$iters" | tail -1)
    r=$(./target/release/rsnet bench network --backend cpu --batch "$batch" --iters "$iters" 2>/dev/null | tail -1)
    python3 - "$t" "$r" <<'PY'
import json, sys
t, r = json.loads(sys.argv[1]), json.loads(sys.argv[2])
print(json.dumps({"batch": r["batch"], "torch_patches_per_s": round(t["patches_per_s"], 2),
                  "rsnet_patches_per_s": round(r["patches_per_s"], 2),
                  "torch_ms_per_batch": round(t["ms_per_batch"], 1), "rsnet_ms_per_batch": round(r["ms_per_batch"], 1),
                  "ratio": round(r["patches_per_s"] / t["patches_per_s"], 2),
                  "rsnet_gflop_per_s": round(r["gflop_per_s"], 1), "rsnet_peak_rss_mib": r["peak_rss_mib"]}))
PY
  done
done
