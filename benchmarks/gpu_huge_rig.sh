#!/usr/bin/env bash
# After gpu_session.sh on the same warm machine: install the carried usd-core wheel (.whl/)
# and run the huge rig and the end-to-end resample benchmark on CUDA, output under $OUT.
# The wheel, once, here: python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12
#   --platform manylinux_2_28_x86_64 -d .whl usd-core==26.11   (and ignore .whl/ in .git/info/exclude)
set -u
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/usdsite .whl/*.whl || exit 1
export PYTHONPATH=/tmp/site:/tmp/usdsite:$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
mkdir -p "$out"
df -h /tmp | tee "$out/disk.txt"
timeout 420 python3 benchmarks/bench_huge_rig.py --joints 10000 --frames 100000 --device cuda --workdir /tmp/hr \
    --json "$out/huge_rig_cuda.json" 2>&1 | tee "$out/huge_rig_cuda.txt"
timeout 120 python3 benchmarks/bench_resample.py --device cuda 2>&1 | tee "$out/resample_cuda.txt"
