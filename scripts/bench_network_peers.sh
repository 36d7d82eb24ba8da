#!/usr/bin/env bash
# Side-by-side CPU benchmark of the spectral network: PyTorch eager, ONNX Runtime,
# OpenVINO f32 and bf16 (the reference module python/rsnet_ref.py exported to ONNX, same
# seeded weights and input), rsnet f32 and bf16; same thread count, one warm-up, median of
# the timed rounds. Prints one JSON line per engine, then a table with patches/s and each
# engine's ratio to rsnet f32 and bf16. About 1 minute a round on an idle 2-core machine.
# ROUNDS=N runs every engine N times, interleaved (one engine after another in each round),
# and the table gives each engine's median over the rounds: a shared VM drifts by ±20 %
# over a minute, which one engine alone in one stretch would take as its figure.
# SIZE=N sets the peers' input side (default 64, the bundled weights' — rsnet runs the
# bundled weights, so pass SIZE only with RSNET_WEIGHTS_DIR pointing at weights of that side).
# Where the CPU has neither AVX-512 BF16 nor AMX the bf16 rows are skipped (rsnet refuses).
# Usage: [ROUNDS=3] [SIZE=64] scripts/bench_network_peers.sh [PYTHON] [BATCH] [THREADS]
#   PYTHON: a python with torch, onnxruntime and openvino (default .venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${1:-.venv/bin/python}
BATCH=${2:-16}
THREADS=${3:-2}
ITERS=${ITERS:-7}
ROUNDS=${ROUNDS:-1}
SIZE=${SIZE:-64}
BF16=0
grep -qwE 'avx512_bf16|amx_bf16' /proc/cpuinfo && BF16=1
cargo build --release --quiet
echo "load: $(uptime)" >&2
results=()
peer() { # name, extra args
  local name=$1; shift
  local line
  line=$("$PY" python/bench_torch.py --batch "$BATCH" --iters "$ITERS" --warmup 1 \
    --input-size "$SIZE" --threads "$THREADS" "$@" 2>/dev/null | tail -1)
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
for ((round = 1; round <= ROUNDS; round++)); do
  echo "round $round of $ROUNDS: $(uptime)" >&2
  mine "rsnet f32" f32
  if [ "$BF16" = 1 ]; then mine "rsnet bf16" bf16; fi
  peer "pytorch eager f32" --engine torch
  peer "onnxruntime f32" --engine onnxruntime
  peer "openvino f32" --engine openvino --precision f32
  if [ "$BF16" = 1 ]; then peer "openvino bf16" --engine openvino --precision bf16; fi
done
python3 - "$BATCH" "$SIZE" "${results[@]}" <<'PY'
import json, statistics, sys
batch, size, rows = sys.argv[1], sys.argv[2], [a.split("=", 1) for a in sys.argv[3:]]
runs = {}
for name, line in rows:
    runs.setdefault(name, []).append(json.loads(line)["patches_per_s"])
got = {name: statistics.median(v) for name, v in runs.items()}
f32, bf16 = got["rsnet f32"], got.get("rsnet bf16")
n = len(runs["rsnet f32"])
print(f"\nbatch {batch}, {size}², patches/s, median of {n} interleaved round(s) (ratio = rsnet / engine)")
print(f"{'engine':<20} {'patches/s':>10} {'rsnet f32 ×':>12} {'rsnet bf16 ×':>13}  rounds")
for name, v in got.items():
    each = " ".join(f"{x:.1f}" for x in runs[name])
    b = f"{bf16 / v:>13.2f}" if bf16 else f"{'-':>13}"
    print(f"{name:<20} {v:>10.1f} {f32 / v:>12.2f} {b}  {each}")
PY
echo "load: $(uptime)" >&2
