#!/usr/bin/env bash
# The one-shot device check, run from a prepared bundle on a machine with a GPU and no Rust
# toolchain (build the bundle here first: scripts/gpu_bundle.sh). In one call it
#   1. prints the card (nvidia-smi, vulkaninfo --summary),
#   2. checks that the adapter rsnet opens is a hardware one (not lavapipe/llvmpipe or another
#      CPU driver) unless --allow-software; --adapter NAME (WGPU_ADAPTER_NAME) picks one,
#   3. runs the GPU test binaries (GPU vs CPU, the planner's included) with RSNET_REQUIRE_GPU=1,
#   4. benchmarks the network (`rsnet bench network --backend gpu`) at batches 1, 16, 64 and
#      the planner (`rsnet bench planner --backend gpu`), with trusted and with checked shaders
#      (RSNET_GPU_CHECKED_SHADERS=1); the network at the first and last batch also with
#      split-K off (RSNET_GPU_TARGET_WORKGROUPS=1) and forced to a 132-SM card's 264, and at
#      the first batch with the small-board tiles (RSNET_GPU_TILES=small), whose GPU-vs-CPU
#      network test also runs once,
#   5. runs PyTorch CUDA eager fp32 (TF32 off, python/bench_torch.py) beside it when
#      `python3 -c "import torch"` works and sees a CUDA device,
# each step under its own timeout, and writes one summary (Markdown, raw JSON lines kept).
#
#   scripts/gpu_check.sh [--bundle DIR] [--out DIR] [--allow-software] [--adapter NAME] [--quick]
#
# --bundle: the prepared folder (default target/gpu-bundle). --out: where the summary and logs
# go (default $OUT when set, as on the lent machines, else gpu_check_out); the summary is
# OUTDIR/summary.md. --quick: few iterations (what the software-adapter rehearsal uses).
# Env: ITERS (network iterations, default 20), PLAN_ITERS (planner cycles, default 200),
# BATCHES (default "1 16 64"), TEST_TIMEOUT / BENCH_TIMEOUT (seconds per step, default 90 / 60).
set -uo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"
BUNDLE=target/gpu-bundle
OUTDIR="${OUT:-gpu_check_out}"
ALLOW_SOFTWARE=0
QUICK=0
while [ $# -gt 0 ]; do
    case "$1" in
        --bundle) BUNDLE="$2"; shift 2 ;;
        --out) OUTDIR="$2"; shift 2 ;;
        --allow-software) ALLOW_SOFTWARE=1; shift ;;
        --adapter) export WGPU_ADAPTER_NAME="$2"; shift 2 ;;
        --quick) QUICK=1; shift ;;
        -h|--help) sed -n '2,25p' "$0"; exit 0 ;;
        *) echo "gpu_check: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
if [ "$QUICK" = 1 ]; then
    ITERS="${ITERS:-2}"; PLAN_ITERS="${PLAN_ITERS:-20}"
fi
ITERS="${ITERS:-20}"
PLAN_ITERS="${PLAN_ITERS:-200}"
BATCHES="${BATCHES:-1 16 64}"
TEST_TIMEOUT="${TEST_TIMEOUT:-90}"
BENCH_TIMEOUT="${BENCH_TIMEOUT:-60}"
RSNET="$BUNDLE/bin/rsnet"
[ -x "$RSNET" ] || { echo "gpu_check: no $RSNET; run scripts/gpu_bundle.sh first" >&2; exit 2; }
mkdir -p "$OUTDIR/logs"
SUMMARY="$OUTDIR/summary.md"
STEPS="$OUTDIR/steps.tsv"
JSONL="$OUTDIR/results.jsonl"
: > "$STEPS"; : > "$JSONL"
T0=$(date +%s)
failed=0

# step NAME TIMEOUT CMD... : runs CMD under its timeout, output in logs/NAME.log; records
# the exit status and seconds; the last line of stdout that is JSON goes to results.jsonl.
step() {
    local name="$1" limit="$2"; shift 2
    local t=$(date +%s)
    echo "== $name (timeout ${limit} s)"
    timeout --kill-after=5 "$limit" "$@" > "$OUTDIR/logs/$name.log" 2>&1
    local rc=$?
    local dt=$(( $(date +%s) - t ))
    local json
    json=$(grep -E '^\{.*\}$' "$OUTDIR/logs/$name.log" | tail -1)
    if [ -n "$json" ]; then
        printf '{"step":"%s",%s\n' "$name" "${json#\{}" >> "$JSONL"
    fi
    local what=ok
    [ $rc -eq 0 ] || what="FAILED (exit $rc$([ $rc -eq 124 ] && echo ', timed out'))"
    [ $rc -eq 0 ] || failed=$((failed + 1))
    printf '%s\t%s\t%s\n' "$name" "$what" "$dt" >> "$STEPS"
    echo "   $what in ${dt} s"
    return $rc
}

# --- 1. the machine and the card -----------------------------------------------------------
{
    echo "date: $(date -u +%FT%TZ)"
    echo "host: $(uname -n) $(uname -m), $(nproc) cores"
    cat "$BUNDLE/MANIFEST.txt" 2>/dev/null | head -2
} > "$OUTDIR/machine.txt"
if command -v nvidia-smi >/dev/null; then
    timeout 20 nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv \
        > "$OUTDIR/logs/nvidia-smi.log" 2>&1
fi
if command -v vulkaninfo >/dev/null; then
    timeout 30 vulkaninfo --summary > "$OUTDIR/logs/vulkaninfo.log" 2>&1
fi

# --- 2. which adapter rsnet opens ----------------------------------------------------------
step adapter "$BENCH_TIMEOUT" "$RSNET" bench planner --backend gpu --iters 5
adapter=$(grep -o '"adapter":"[^"]*"' "$OUTDIR/logs/adapter.log" | head -1 | cut -d'"' -f4)
software=0
if [ -z "$adapter" ]; then
    adapter="(none: $(tail -1 "$OUTDIR/logs/adapter.log"))"
    software=2
elif echo "$adapter" | grep -qiE '\(Cpu,|llvmpipe|lavapipe|softpipe|swiftshader|basic render'; then
    software=1
fi
echo "   adapter: $adapter"
proceed=1
if [ $software -eq 2 ]; then
    proceed=0; why="rsnet opened no GPU adapter"
elif [ $software -eq 1 ] && [ $ALLOW_SOFTWARE != 1 ]; then
    proceed=0; why="the adapter is a software (CPU) driver; pass --allow-software to run anyway, or --adapter NAME"
fi

if [ $proceed = 1 ]; then
    # --- 3. GPU tests ------------------------------------------------------------------------
    # The test binaries find tests/data and the weights through CARGO_MANIFEST_DIR, which
    # cargo would set: here it is this checkout.
    for t in "$BUNDLE"/tests/*; do
        n=$(basename "$t")
        RSNET_REQUIRE_GPU=1 CARGO_MANIFEST_DIR="$ROOT" step "test_$n" "$TEST_TIMEOUT" "$t"
    done
    # The whole network once more with the 128-invocation / 8 KiB tiles (forced).
    if [ -x "$BUNDLE/tests/gpu_network" ]; then
        RSNET_GPU_TILES=small RSNET_REQUIRE_GPU=1 CARGO_MANIFEST_DIR="$ROOT" \
            step test_gpu_network_small_tiles "$TEST_TIMEOUT" "$BUNDLE/tests/gpu_network"
    fi

    # --- 4. benchmarks, trusted and checked shaders -----------------------------------------
    first=$(echo $BATCHES | awk '{print $1}')
    last=$(echo $BATCHES | awk '{print $NF}')
    for b in $BATCHES; do
        step "network_gpu_b$b" "$BENCH_TIMEOUT" "$RSNET" bench network --backend gpu --batch "$b" --iters "$ITERS"
        if [ "$b" = "$first" ] || [ "$b" = "$last" ]; then
            RSNET_GPU_CHECKED_SHADERS=1 step "network_gpu_checked_b$b" "$BENCH_TIMEOUT" \
                "$RSNET" bench network --backend gpu --batch "$b" --iters "$ITERS"
            # Split-K off and on (the default is by device type: 264 on a discrete card, 1
            # on a CPU driver), for what the split buys on this card.
            RSNET_GPU_TARGET_WORKGROUPS=1 step "network_gpu_nosplit_b$b" "$BENCH_TIMEOUT" \
                "$RSNET" bench network --backend gpu --batch "$b" --iters "$ITERS"
            RSNET_GPU_TARGET_WORKGROUPS=264 step "network_gpu_split264_b$b" "$BENCH_TIMEOUT" \
                "$RSNET" bench network --backend gpu --batch "$b" --iters "$ITERS"
        fi
        if [ "$b" = "$first" ]; then
            RSNET_GPU_TILES=small step "network_gpu_small_tiles_b$b" "$BENCH_TIMEOUT" \
                "$RSNET" bench network --backend gpu --batch "$b" --iters "$ITERS"
        fi
    done
    step planner_gpu "$BENCH_TIMEOUT" "$RSNET" bench planner --backend gpu --iters "$PLAN_ITERS"
    RSNET_GPU_CHECKED_SHADERS=1 step planner_gpu_checked "$BENCH_TIMEOUT" \
        "$RSNET" bench planner --backend gpu --iters "$PLAN_ITERS"
    step planner_cpu "$BENCH_TIMEOUT" "$RSNET" bench planner --backend cpu --iters "$PLAN_ITERS"
    step navigate_loop "$BENCH_TIMEOUT" "$RSNET" bench navigate --frames "$ITERS"

    # --- 5. PyTorch CUDA beside it ----------------------------------------------------------
    if timeout 60 python3 -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 3)" \
        > "$OUTDIR/logs/torch_probe.log" 2>&1; then
        for b in $BATCHES; do
            step "torch_cuda_b$b" "$BENCH_TIMEOUT" python3 python/bench_torch.py --cuda --heads \
                --batch "$b" --iters "$ITERS"
        done
    else
        echo "== PyTorch CUDA not available: skipped"
        echo "torch_cuda	skipped (no torch with CUDA: $(tail -1 "$OUTDIR/logs/torch_probe.log"))	0" >> "$STEPS"
    fi
fi

# --- the summary ----------------------------------------------------------------------------
total=$(( $(date +%s) - T0 ))
{
    echo "# rsnet device check"
    echo
    sed 's/^/    /' "$OUTDIR/machine.txt"
    [ -s "$OUTDIR/logs/nvidia-smi.log" ] && { echo; echo "nvidia-smi:"; echo; sed 's/^/    /' "$OUTDIR/logs/nvidia-smi.log"; }
    if [ -s "$OUTDIR/logs/vulkaninfo.log" ]; then
        echo; echo "vulkaninfo --summary (devices):"; echo
        grep -E "deviceName|driverName|driverInfo|deviceType|apiVersion" "$OUTDIR/logs/vulkaninfo.log" | sed 's/^/    /'
    fi
    echo
    echo "Adapter rsnet opened: **$adapter**"
    [ $proceed = 1 ] || { echo; echo "**Stopped: $why.**"; }
    echo
    echo "## Steps"
    echo
    echo "| step | result | seconds |"
    echo "|---|---|---|"
    awk -F'\t' '{printf "| %s | %s | %s |\n", $1, $2, $3}' "$STEPS"
    echo
    echo "Total: ${total} s. Iterations: network $ITERS, planner $PLAN_ITERS."
    if ls "$OUTDIR"/logs/test_*.log >/dev/null 2>&1; then
        echo
        echo "## Tests"
        echo
        for f in "$OUTDIR"/logs/test_*.log; do
            printf -- '- %s: %s\n' "$(basename "$f" .log | sed 's/^test_//')" \
                "$(grep -E '^test result' "$f" | tail -1 || echo 'no result line')"
            grep -E '^test .* FAILED$|panicked' "$f" | head -5 | sed 's/^/    /'
        done
    fi
    if [ -s "$JSONL" ] && command -v python3 >/dev/null; then
        echo
        python3 - "$JSONL" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
net = [r for r in rows if r.get("what") == "network"]
if net:
    print("## Network (bundled weights; `_checked`: RSNET_GPU_CHECKED_SHADERS=1; `_nosplit` / "
          "`_split264`: RSNET_GPU_TARGET_WORKGROUPS=1 / 264; `_small_tiles`: RSNET_GPU_TILES=small)\n")
    print("| step | backend | input | batch | ms/batch | patches/s | kernel ms | dispatches/pass | passes "
          "| tiles | split target | median workgroups/dispatch |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in net:
        k = r.get("kernel_ms")
        print(f"| {r['step']} | {r['backend']} | {r['input_size']}² | {r['batch']} | {r['ms_per_batch']:.3f} | "
              f"{r['patches_per_s']:.1f} | {'-' if k is None else f'{k:.3f}'} | "
              f"{r.get('dispatches_per_pass')} | {r.get('passes_per_batch')} | {r.get('tiles')} | "
              f"{r.get('target_workgroups')} | {r.get('median_workgroups_per_dispatch')} |")
    print()
pl = [r for r in rows if r.get("what") == "planner"]
if pl:
    print("## Planner (one Smooth-MPPI cycle; `_checked`: RSNET_GPU_CHECKED_SHADERS=1)\n")
    print("| step | backend | K × T | mean ms | median ms | min ms |")
    print("|---|---|---|---|---|---|")
    for r in pl:
        print(f"| {r['step']} | {r['backend']} {r.get('adapter') or ''} | {r['samples']} × {r['horizon']} | "
              f"{r['ms_per_cycle']:.4f} | {r['median_ms']:.4f} | {r['min_ms']:.4f} |")
    print()
tc = [r for r in rows if str(r.get("impl", "")).startswith("pytorch")]
if tc:
    print("## PyTorch CUDA eager fp32 (TF32 off)\n")
    print("| step | device | batch | record |")
    print("|---|---|---|---|")
    for r in tc:
        rec = {k: v for k, v in r.items() if k not in ("step",)}
        print(f"| {r['step']} | {r.get('device', '?')} | {r.get('batch', '?')} | `{json.dumps(rec)}` |")
    print()
PY
    fi
    echo
    echo "## Raw JSON lines"
    echo
    echo '```'
    cat "$JSONL"
    echo '```'
} > "$SUMMARY"
echo "gpu_check: $failed step(s) failed, ${total} s; summary in $SUMMARY"
[ $proceed = 1 ] || exit 3
[ $failed -eq 0 ]
