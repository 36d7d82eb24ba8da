#!/usr/bin/env bash
# One prepared run on a machine with a real GPU: build, check GPU against CPU, benchmark both,
# and PyTorch CUDA (fp32, TF32 off) on the same card when torch is installed.
#
#   scripts/gpu_check.sh [OUTDIR]        (default: gpu_check_out/)
#
# Every figure is written with the card's name; paste the summary into BENCHMARKS.md.
# Env: ITERS (timed iterations, default 20), BATCHES (default "1 64"), SKIP_TESTS=1.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-gpu_check_out}"
ITERS="${ITERS:-20}"
BATCHES="${BATCHES:-1 64}"
mkdir -p "$OUT"
log() { echo "== $*" | tee -a "$OUT/summary.txt"; }
: > "$OUT/summary.txt"

log "date: $(date -u +%FT%TZ)  commit: $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
if command -v nvidia-smi >/dev/null; then
    log "card: $(nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | head -1)"
fi
command -v vulkaninfo >/dev/null && vulkaninfo --summary 2>/dev/null | grep -E "deviceName|driverName|apiVersion" | tee -a "$OUT/summary.txt"

log "build"
cargo build --release --all-targets 2>&1 | tail -3 | tee -a "$OUT/summary.txt"
[ "${PIPESTATUS[0]}" -eq 0 ] || { log "BUILD FAILED"; exit 1; }

status=0
if [ "${SKIP_TESTS:-0}" != 1 ]; then
    log "GPU vs CPU tests (RSNET_REQUIRE_GPU=1)"
    RSNET_REQUIRE_GPU=1 timeout 900 cargo test --release --test gpu_kernels --test gpu_network \
        --test gpu_fallback --test gpu_context -- --nocapture > "$OUT/tests.txt" 2>&1
    status=$?
    grep -E "^test |test result|rel\)|dispatches" "$OUT/tests.txt" | tee -a "$OUT/summary.txt"
    [ $status -eq 0 ] || log "TESTS FAILED (see $OUT/tests.txt)"
fi

for b in $BATCHES; do
    for be in gpu cpu; do
        log "rsnet bench network --backend $be --batch $b --iters $ITERS"
        timeout 600 ./target/release/rsnet bench network --backend "$be" --batch "$b" --iters "$ITERS" \
            2> "$OUT/bench_${be}_b$b.err" | tail -1 | tee "$OUT/bench_${be}_b$b.json" | tee -a "$OUT/summary.txt"
        grep "backend" "$OUT/bench_${be}_b$b.err" | tee -a "$OUT/summary.txt"
    done
done

if python3 -c "import torch; assert torch.cuda.is_available()" 2>/dev/null; then
    for b in $BATCHES; do
        log "python/bench_torch.py --cuda --batch $b (fp32, TF32 off)"
        timeout 600 python3 python/bench_torch.py --cuda --batch "$b" --iters "$ITERS" 2>&1 | tail -1 \
            | tee "$OUT/torch_cuda_b$b.json" | tee -a "$OUT/summary.txt"
    done
else
    log "torch with CUDA not available: PyTorch reference skipped"
fi
log "done (tests exit $status); results in $OUT/"
exit $status
