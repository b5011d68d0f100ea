#!/usr/bin/env bash
# One benchmark run on a machine with a GPU: unpack the carried Warp wheel,
# then run the CUDA check, bench_cuda.py and the kernel benchmark, saving their output under $OUT.
# --quick (little device time left): the benchmark at the main size only;
# --bezier: the same, the Bezier's rows only; --lean: each method's default kernel and
# the fitted Bezier's rows, without the variants (what the targets read).
# --decide (little device time): the Bezier's lean rows and the peers first, then the
# CUDA check, so that a run cut short by the device budget still has the deciding rows;
# --few (the least): the same with only the variants that decide the defaults (DECIDING).
# --diag: then benchmarks/gpu_diag.sh (also a call of its own on the warm machine).
# Carry .gpu/cache too where benchmarks/gpu_cache.sh made it: less compiling on device time.
set -u
cp .gpu/b/* /tmp/wp/ && mkdir -p /tmp/site && cat /tmp/wp/part_* | xz -d -T0 | tar -C /tmp/site -xf - || exit 1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
# kernels built beforehand on the development machine (benchmarks/gpu_cache.sh), if carried
if [ -d .gpu/cache ]; then export WARP_CACHE_PATH=$PWD/.gpu/cache; fi
out=${OUT:-/tmp/out}
mkdir -p "$out"
bench=(--repeats 5 --stream 10000x1000000)
diag=0
check_first=1
for arg in "$@"; do
    case $arg in
        --quick) bench=(--repeats 3 --sizes 1024x100000) ;;
        --bezier) bench=(--repeats 3 --sizes 1024x100000 --methods bezier) ;;
        --lean) bench=(--repeats 3 --sizes 1024x100000 --lean) ;;
        --decide) bench=(--repeats 3 --sizes 1024x100000 --lean --methods bezier); check_first=0 ;;
        --few) bench=(--repeats 3 --sizes 1024x100000 --lean --few --methods bezier); check_first=0 ;;
        --diag) diag=1 ;;
    esac
done
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$out/gpu.txt"
date -u | tee -a "$out/gpu.txt"
python3 -c "import torch; print('torch', torch.__version__)" 2>&1 | tee -a "$out/gpu.txt"
check() { timeout 90 python3 benchmarks/cuda_check.py 2>&1 | tee "$out/cuda_check.txt"; }
if [ $check_first = 1 ]; then check; fi
# the open targets' rows first: one-shot set-up + call (both memory pool settings, and slerp's arc and
# polynomial forms: ARC_DENSITY on CUDA) at 10, 100
# and 1,000 frames a key, where "auto" on CUDA would have to choose the fitted curve; FK; reduce
timeout 240 python3 benchmarks/bench_cuda.py --per-key 10,100,1000 2>&1 | tee "$out/bench_cuda.txt"
# where a one-shot call's time goes: the host's steps before its launch, and the device's
timeout 60 python3 benchmarks/cuda_profile.py --parts oneshot,phases --keys 10000 --pool keep 2>&1 \
    | tee "$out/cuda_profile_oneshot.txt"
timeout 480 python3 benchmarks/bench_kernels.py --device cuda "${bench[@]}" --json "$out/gpu.json" \
    2>&1 | tee "$out/bench_gpu.txt"
if [ $check_first = 0 ]; then check; fi
if [ $diag = 1 ]; then
    bash benchmarks/gpu_diag.sh
fi
