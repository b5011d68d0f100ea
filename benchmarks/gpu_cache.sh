#!/usr/bin/env bash
# Before a GPU run, on the development machine (no GPU needed): fill .gpu/cache with what the
# GPU machine's Warp (the carried pack, unpacked to /tmp/warp-pack) would otherwise compile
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
import variants
from warpquat._kernels import bezier, elementwise, fit, interpolate, prepare, values
library = [prepare, interpolate.sample_held.module, interpolate.sample_lerp.module, interpolate.sample_nlerp.module,
           interpolate.sample_slerp.module, bezier, fit, values, elementwise]
for module in library:
    wp.load_module(module, device="cpu")
# --lean's kernel variants: (family, register cap, terms); the six-term fit is the smooth
# and dense keys', the ten-term one the wild keys' (and the smooth keys' "10 terms only")
cases = [("bezier_fit_fitted", None, 10), ("bezier_fit", 80, 10), ("bezier_fit_eager", None, 10),
         ("bezier_fit_pairs", None, 10)]
cases += [(f, None, n) for f in ("bezier_fit", "bezier_fit_lean", "bezier_fit_fitted_lean", "bezier_fit_fitted",
                                 "bezier_fit_exact") for n in (6, 10)]
cases += [(f, None, 6) for f in ("bezier_fit_eager", "bezier_fit_pairs")]
for module in library + [peers] + [variants.sampling_variant(f, registers=r, terms=n).module for f, r, n in cases]:
    wp.compile_aot_module(module, arch=90, use_ptx=False)
print(f"warp {wp.config.version}: cache in .gpu/cache")
PY
du -sh .gpu/cache
