#!/usr/bin/env bash
# GPU correctness and speed figures on the lent machine (../shared/gpu/README.md), after the
# two staging calls. Writes logs to $OUT (or out/device).
set -uo pipefail
export PYTHONPATH=/tmp/w/site:$PWD PYTHONUNBUFFERED=1
out=${OUT:-out/device}; mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$out/gpu.txt"
run() { echo "== $*"; "$@"; }
{
run python3 tools/device_parity.py --scene disk --steps 200 --set eps=0.2
run python3 tools/device_parity.py --scene disk --steps 1000 --set eps=0
run python3 tools/device_parity.py --scene expansion_1d --steps 500
run python3 tools/device_parity.py --scene sphere --steps 100
run python3 -m sphwarp check disk --device cuda:0 --json
run python3 -m sphwarp check expansion_1d --device cuda:0 --json
run python3 -m sphwarp bench --device cuda:0 --json ${BENCH_SIZES:+--n $BENCH_SIZES}
} 2>&1 | grep -v "^Warp CUDA warning" | tee "$out/device_log.txt"
