#!/usr/bin/env bash
# Side-by-side CPU benchmark of the spectral network at 224²: PyTorch eager, ONNX Runtime,
# OpenVINO f32 and bf16 (the reference module python/rsnet_ref.py exported to ONNX, same
# seeded weights and input), rsnet f32 and bf16; same thread count, one warm-up, median of
# the timed rounds. Prints one JSON line per engine, then a table with patches/s and each
# engine's ratio to rsnet f32 and bf16. About 2–3 minutes on an idle 2-core machine.
# Usage: scripts/bench_network_peers.sh [PYTHON] [BATCH] [THREADS]
#   PYTHON: a python with torch, onnxruntime and openvino (default .venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${1:-.venv/bin/python}
BATCH=${2:-16}
THREADS=${3:-2}
ITERS=${ITERS:-7}
cargo build --release --quiet
echo "load: $(uptime)" >&2
results=()
peer() { # name, extra args
  local name=$1; shift
  local line
  line=$("$PY" python/bench_torch.py --batch "$BATCH" --iters "$ITERS" --warmup 1 \
    --threads "$THREADS" "$@" 2>/dev/null | tail -1)
  echo "$line"
  results+=("$name=$line")
}
mine() { # name, precision
  local line
  line=$(RAYON_NUM_THREADS=$THREADS ./target/release/rsnet bench network --backend cpu \
    --precision "$2" --batch "$BATCH" --iters "$ITERS" 2>/dev/null | tail -1)
  echo "$line"
  results+=("$1=$line")
}
mine "rsnet f32" f32
mine "rsnet bf16" bf16
peer "pytorch eager f32" --engine torch
peer "onnxruntime f32" --engine onnxruntime
peer "openvino f32" --engine openvino --precision f32
peer "openvino bf16" --engine openvino --precision bf16
python3 - "$BATCH" "${results[@]}" <<'PY'
import json, sys
batch, rows = sys.argv[1], [a.split("=", 1) for a in sys.argv[2:]]
got = {name: json.loads(line)["patches_per_s"] for name, line in rows}
f32, bf16 = got["rsnet f32"], got["rsnet bf16"]
print(f"\nbatch {batch}, 224², patches/s (ratio = rsnet / engine)")
print(f"{'engine':<20} {'patches/s':>10} {'rsnet f32 ×':>12} {'rsnet bf16 ×':>13}")
for name, v in got.items():
    print(f"{name:<20} {v:>10.1f} {f32 / v:>12.2f} {bf16 / v:>13.2f}")
PY
echo "load: $(uptime)" >&2
