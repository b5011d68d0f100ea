"""What the CUDA compiler made of the sampling kernels: registers, local memory, stores.

    python benchmarks/cuda_diag.py                 # attributes of every sampling kernel
    python benchmarks/cuda_diag.py --ptx DIR       # also compile to PTX in DIR and count
                                                   # each kernel's global stores by width
    python benchmarks/cuda_diag.py --launch nlerp:seg --repeats 3   # for a profiler

The attributes come from the driver (cuFuncGetAttribute on the loaded functions): local
memory per thread is where ptxas spills registers. The PTX count shows whether a quaternion
leaves a thread as one 16-byte store (st.v4.f32, global or generic address space) or four
4-byte ones. Needs CUDA; not part of the test suite.
"""

from __future__ import annotations

import argparse
import ctypes
import re
import sys
from pathlib import Path

import numpy as np

# (method, family of warpquat._kernels.sampling_variant, Sampler options)
FAMILIES = {
    "held": ("held", dict(method="held")),
    "nlerp": ("nlerp", dict(method="nlerp")),
    "slerp": ("slerp_arc", dict(method="slerp", slerp_form="arc")),
    "bezier": ("bezier_arcs_full", dict(method="bezier", slerp_form="arc")),
}
# the fitted Bezier (smooth keys, segment by segment only): name -> sampling_variant family
FIT_VARIANTS = {"seg": "bezier_fit", "fitted": "bezier_fit_fitted", "exact": "bezier_fit_exact",
                "eager": "bezier_fit_eager", "pairs": "bezier_fit_pairs", "lean": "bezier_fit_lean"}
# name -> sampling_variant options
VARIANTS = {"frames": dict(by_segment=False), "frames-v16": dict(by_segment=False, store="vector"),
            "seg": dict(by_segment=True), "seg-v16": dict(by_segment=True, store="vector")}
_ATTRS = {"regs": 4, "local_bytes": 3, "max_threads": 0}


def function_attributes(func_handle: int) -> dict:
    cuda = ctypes.CDLL("libcuda.so.1")
    out = {}
    for name, attr in _ATTRS.items():
        value = ctypes.c_int(-1)
        rc = cuda.cuFuncGetAttribute(ctypes.byref(value), ctypes.c_int(attr), ctypes.c_void_p(func_handle))
        out[name] = value.value if rc == 0 else f"rc={rc}"
    return out


def make_sampler(wq, method: str, options: dict, joints: int, frames: int, *, smooth: bool = False):
    rng = np.random.default_rng(1)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_kernels import make_data

    keys, key_times, sample_times = make_data(rng, joints, frames, smooth=smooth)
    return wq.Sampler(keys, key_times, device="cuda", **options), sample_times


# global or generic address space (a store through a cast pointer is generic), any cache
# operator; not .local, .shared or .param
_ST = r"\bst(\.global)?(\.(wb|cg|cs|wt))?"
_LD = r"\bld(\.global)?(\.(ca|cg|cs|lu|cv|nc))?"


def ptx_store_counts(cache_dir: Path) -> list[tuple[str, dict]]:
    """Per kernel entry in the PTX under cache_dir: its global stores and loads by width."""
    rows = []
    for ptx in sorted(cache_dir.rglob("*.ptx")):
        text = ptx.read_text(errors="replace")
        for match in re.finditer(r"\.entry\s+(\w+)\((.*?)\n\}\n", text, re.S):
            name, body = match.group(1), match.group(2)
            if "sample" not in name:
                continue
            counts = {key: len(re.findall(pattern, body)) for key, pattern in (
                ("st.v4.f32", _ST + r"\.v4\.f32"), ("st.f32", _ST + r"\.f32\s"),
                ("ld.v4.f32", _LD + r"\.v4\.f32"), ("ld.f32", _LD + r"\.f32\s"),
                ("local", r"\b(ld|st)\.local"))}
            rows.append((name, counts))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ptx", type=Path, help="compile to PTX in this (new) kernel cache folder and scan it")
    parser.add_argument("--launch", metavar="METHOD:VARIANT",
                        help=f"only launch this kernel (for ncu); variants {list(VARIANTS)}; "
                             f"bezier-fit:{'|'.join(FIT_VARIANTS)} (smooth keys)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--terms", type=int, choices=(6, 10), help="the fitted Bezier's terms (default: the "
                        "sampler's choice, six for these smooth keys)")
    parser.add_argument("--size", default="1024x100000")
    args = parser.parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    if args.ptx:
        wp.config.cuda_output = "ptx"
        wp.config.kernel_cache_dir = str(args.ptx)
    wp.init()
    from variants import force_fit_terms, sample_with, sampling_variant

    import warpquat as wq
    from warpquat._kernels import fit as fit_k

    if not wp.is_cuda_available():
        print("cuda_diag: no CUDA device", file=sys.stderr)
        return 2
    joints, frames = (int(x) for x in args.size.lower().split("x"))
    device = wp.get_device("cuda")
    if args.launch:
        method, variant = args.launch.split(":")
        if method == "bezier-fit":
            sampler, sample_times = make_sampler(wq, "bezier", dict(method="bezier", bezier_evaluation="fitted"),
                                                 joints, frames, smooth=True)
            if args.terms:
                force_fit_terms(sampler, args.terms)
            kernel = sampling_variant(FIT_VARIANTS[variant], terms=sampler._fit_tables().terms)
        else:
            family, options = FAMILIES[method]
            sampler, sample_times = make_sampler(wq, method, options, joints, frames)
            kernel = sampling_variant(family, **VARIANTS[variant])
        st = wp.array(sample_times, dtype=wp.float64, device=device)
        out = wp.empty((frames, joints), dtype=wp.quatf, device=device)
        for _ in range(args.repeats):
            sample_with(sampler, kernel, st, out)
        wp.synchronize_device(device)
        return 0
    print(f"cuda_diag: {device.name}, warp {wp.config.version}, arch sm_{device.arch}")
    for method, (family, options) in FAMILIES.items():
        sampler, sample_times = make_sampler(wq, method, options, 64, 1000)
        st = wp.array(sample_times, dtype=wp.float64, device=device)
        for variant, variant_options in VARIANTS.items():
            kernel = sampling_variant(family, **variant_options)
            sample_with(sampler, kernel, st)
            for sig, ovl in kernel.overloads.items():
                if "qf4" not in sig:  # the float32 overload
                    continue
                hooks = ovl.module.get_kernel_hooks(ovl, device)
                attrs = function_attributes(hooks.forward)
                print(f"  {method:7s} {variant:11s} " +
                      "  ".join(f"{k}={v}" for k, v in attrs.items()))
    sampler, sample_times = make_sampler(wq, "bezier", dict(method="bezier", bezier_evaluation="fitted"), 64, 1000,
                                         smooth=True)
    st = wp.array(sample_times, dtype=wp.float64, device=device)
    if args.terms:
        force_fit_terms(sampler, args.terms)
    terms = sampler._fit_tables().terms  # smooth keys: six terms, unless --terms
    for name, kernel in [("build", fit_k.FIT_KERNELS[terms][0])] + [(v, sampling_variant(f, terms=terms))
                                                                    for v, f in FIT_VARIANTS.items()]:
        if name == "build":
            sampler.sample_device(st)  # loads the kernel's module (the first call also builds the fit)
        else:
            sample_with(sampler, kernel, st)
        attrs = function_attributes(kernel.module.get_kernel_hooks(kernel, device).forward)
        print(f"  bezier-fit {name:7s} " + "  ".join(f"{k}={v}" for k, v in attrs.items()))
    wp.synchronize_device(device)
    if args.ptx:
        print(f"PTX under {args.ptx}: global memory instructions per sampling kernel entry")
        for name, counts in ptx_store_counts(args.ptx):
            print(f"  {name[:90]:90s} " + " ".join(f"{k}={v}" for k, v in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
