#!/usr/bin/env bash
# A short GPU session (little device time left): unpack the carried Warp wheel, run the
# CUDA check and the kernel benchmark at the main size only, output under $OUT.
set -u
cp .gpu/b/* /tmp/wp/ && mkdir -p /tmp/site && cat /tmp/wp/part_* | xz -d -T0 | tar -C /tmp/site -xf - || exit 1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$out/gpu.txt"
timeout 60 python3 benchmarks/cuda_check.py 2>&1 | tee "$out/cuda_check.txt"
timeout 150 python3 benchmarks/bench_kernels.py --device cuda --repeats 3 --sizes 1024x100000 --json "$out/gpu.json" \
    2>&1 | tee "$out/bench_gpu.txt"
