#!/usr/bin/env bash
# One-GPU benchmark for undemon (issue #18), in under 5 minutes:
#   d_dis_p training steps/s at 256x512, batch 4 and 8: fp32, bf16-mixed, and trainer=gpu's defaults
#   (bf16-mixed, channels_last, compiled nets and losses, cuDNN benchmark) — the real Lightning step —
#   peak GPU memory, the loader rate at KITTI size with the machine's workers, DispNet validation
#   throughput, and the projected wall time of the paper's 240K-iteration recipe (target <= 2.5 h).
#
#   bash benchmarks/gpu.sh                 # from the repository root, with the project's venv active
#   BUDGET=200 bash benchmarks/gpu.sh      # seconds after which the remaining rows are skipped
#   bash benchmarks/gpu.sh --json out.json # also write the figures as JSON
#   bash benchmarks/gpu.sh --dry-run       # every code path on the CPU, tiny (what the tests run)
#
# Without CUDA it runs the CPU dry run and says so: a check of the script, not a measurement.
set -euo pipefail

cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python}"
BUDGET="${BUDGET:-270}"

echo "== machine"
if command -v nvidia-smi >/dev/null 2>&1; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
else
    echo "nvidia-smi not found: no NVIDIA GPU visible"
fi
"$PYTHON" -c 'import os, torch; print(f"torch {torch.__version__}, CUDA available: {torch.cuda.is_available()}, CPU cores: {os.cpu_count()}")'

# The hard limit is a little above the budget: compilation of the last row admitted may overrun it.
exec timeout --signal=INT "$((BUDGET + 30))" "$PYTHON" benchmarks/bench_gpu.py --budget "$BUDGET" "$@"
