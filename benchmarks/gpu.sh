#!/usr/bin/env bash
# One-GPU benchmark table for undemon (issue #8), in under 5 minutes:
#   d_dis_p training steps/s at 256x512, batch 4 and 8, fp32 vs bf16, eager vs torch.compile
#   (the real Lightning step: augmentation, all losses, backward, Adam, logging), peak GPU memory,
#   and DispNet inference latency.
#
#   bash benchmarks/gpu.sh                 # from the repository root, with the project's venv active
#   BUDGET=200 bash benchmarks/gpu.sh      # seconds after which remaining rows are skipped
#   bash benchmarks/gpu.sh --json out.json # also write the rows as JSON
#
# On a machine without CUDA it prints which rows it skips and measures one CPU reference row instead,
# so the script itself is checked anywhere (tests/test_benchmarks_smoke.py checks its syntax).
set -euo pipefail

cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python}"
BUDGET="${BUDGET:-270}"

echo "== machine"
if command -v nvidia-smi >/dev/null 2>&1; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
else
    echo "nvidia-smi not found: no NVIDIA GPU visible, GPU rows will be skipped"
fi
"$PYTHON" - <<'PY'
import os

import torch

print(f"torch {torch.__version__}, CUDA available: {torch.cuda.is_available()}, CPU cores: {os.cpu_count()}")
PY

# The hard limit is a little above the budget: compilation of the last row admitted may overrun it.
exec timeout --signal=INT "$((BUDGET + 30))" "$PYTHON" benchmarks/bench_gpu.py --budget "$BUDGET" "$@"
