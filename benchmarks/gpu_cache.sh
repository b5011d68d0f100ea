#!/usr/bin/env bash
# Before a GPU session, on this machine (no GPU needed): fill .gpu/cache with what the
# session's Warp (the carried pack, unpacked to /tmp/warp-pack) would otherwise compile
# there, on device time: the CPU build of warpquat's kernels (cuda_check compares with it)
# and sm_90 cubins (H100, H200) of the CUDA modules the lean benchmark loads. Carry
# .gpu/cache with .gpu/a; gpu_session.sh uses it when it is there. A stale entry is
# harmless: Warp finds modules by the hash of their source and compiles what it lacks.
set -eu
pack=/tmp/warp-pack
if [ ! -d $pack/warp ]; then
    mkdir -p $pack && cat .gpu/a/part_* .gpu/b/part_* | xz -d -T0 | tar -C $pack -xf -
fi
rm -rf .gpu/cache
WARP_CACHE_PATH=$PWD/.gpu/cache PYTHONPATH=$pack:$PWD python3 - <<'PY'
import sys
import warp as wp
wp.config.quiet = True
wp.init()
sys.path.insert(0, "benchmarks")
import peers
from warpquat import _kernels as K
wp.load_module(K, device="cpu")
variants = (("bezier_fit_fitted", None), ("bezier_fit", 80), ("bezier_fit_eager", None),  # --lean's
            ("bezier_fit_pairs", None), ("bezier_fit_lean", None))
lean6 = K.sampling_variant("bezier_fit_lean", terms=6)  # --lean's on the smooth and dense keys (six terms)
for module in [K, peers, lean6.module] + [K.sampling_variant(f, registers=r).module for f, r in variants]:
    wp.compile_aot_module(module, arch=90, use_ptx=False)
print(f"warp {wp.config.version}: cache in .gpu/cache")
PY
du -sh .gpu/cache
