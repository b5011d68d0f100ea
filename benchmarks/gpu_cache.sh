#!/usr/bin/env bash
# Before a GPU run, on the development machine (no GPU needed): fill .gpu/cache with what the
# GPU machine's Warp (the carried pack, unpacked to /tmp/warp-pack) would otherwise compile
# there, on device time. It runs the CUDA scripts' workloads small on the CPU (the CPU
# builds they compare with), then builds sm_90 cubins (H100, H200) of every Warp module those
# runs loaded. Carry .gpu/cache with a call; gpu_session.sh and the scripts that call
# gpu_env.sh use it when it is there. A stale entry is harmless: Warp finds modules by the
# hash of their source and compiles what it lacks.
set -eu
pack=/tmp/warp-pack
# unpacked again where the pack changed (pack-warp.sh writes its digest to .gpu/SHA256)
if ! cmp -s .gpu/SHA256 $pack/.pack-sha256; then
    rm -rf $pack && mkdir -p $pack && cat .gpu/a/part_* .gpu/b/part_* | xz -d -T0 | tar -C $pack -xf -
    cp .gpu/SHA256 $pack/.pack-sha256
fi
rm -rf .gpu/cache
WARP_CACHE_PATH=$PWD/.gpu/cache PYTHONPATH=$pack:$PWD python3 - <<'PY'
import sys
import warp as wp
wp.config.quiet = True
wp.init()
sys.path.insert(0, "benchmarks")
import bench_cuda
import bench_kernels
import cuda_forms
import cuda_profile
bench_cuda.main(["--joints", "8", "--keys", "50", "--fk-frames", "200", "--repeats", "1"])
cuda_forms.main(["--joints", "4", "--frames", "2000", "--per-key", "10,20", "--repeats", "1"])
cuda_profile.main(["--joints", "4", "--keys", "50000", "--parts", "oneshot"])
bench_kernels.main(["--device", "cpu", "--repeats", "1", "--sizes", "8x200", "--lean", "--no-peers"])
# every sampling family (a Warp module each, defined on first use), whichever the runs took
from warpquat._kernels import bezier, interpolate
for family in list(interpolate._FAMILY) + ["slerp_arcs"]:
    interpolate._define(family)
for family in bezier.FAMILIES:
    bezier._define(family)
import warp._src.context as context
modules = [m for m in context.user_modules.values()
           if m.execs or m.name.startswith(("warpquat._kernels.interpolate.", "warpquat._kernels.bezier."))]
for module in modules:
    wp.compile_aot_module(module, arch=90, use_ptx=False)
print(f"warp {wp.config.version}: {len(modules)} modules' sm_90 builds in .gpu/cache")
PY
du -sh .gpu/cache
