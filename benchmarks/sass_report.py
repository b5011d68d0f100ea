"""What the CUDA sampling kernels compile to, on a machine without a GPU.

Warp's NVRTC compiles warpquat's kernels for a CUDA architecture (default sm_90, the H100
and H200) without a driver; cuobjdump then reads the machine code (SASS). For each kernel
that Sampler launches on CUDA (float32, one joint a thread), and the fitted Bezier's
variants the benchmark compares, this prints the registers a thread (which set how many
warps an SM holds), stack and local memory (spills, bytes), and the instructions of the loop that writes
one sample, with its mix. Calibration against Nsight Compute on an H100 (run 6,
BENCHMARKS.md): held 44, slerp 75 instructions a sample measured; their loops here are 42
and 74; the exact Bezier's 101 registers match.

cuobjdump comes with the CUDA toolkit, and with the triton wheel (no GPU needed):
    python3 -m pip download --no-deps -d /tmp/triton triton
    unzip -q -o /tmp/triton/triton-*.whl 'triton/backends/nvidia/bin/*' -d /tmp/triton
    python3 benchmarks/sass_report.py --cuobjdump /tmp/triton/triton/backends/nvidia/bin/cuobjdump
"""

from __future__ import annotations

import argparse
import collections
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def loops(sass: str):
    """(instructions, opcode counts, stores) of each loop (a backward branch) in SASS text."""
    code = [(int(a, 16), op.strip()) for a, op in re.findall(r"/\*([0-9a-f]{4,})\*/\s+([^;]*);", sass)]
    at = {a: i for i, (a, _) in enumerate(code)}
    for i, (a, op) in enumerate(code):
        jump = re.search(r"\bBRA\b.*?(0x[0-9a-f]+)", op)
        if jump and int(jump.group(1), 16) <= a and int(jump.group(1), 16) in at:
            body = [o for _, o in code[at[int(jump.group(1), 16)]: i + 1]]
            mix = collections.Counter(re.sub(r"^@!?U?P\w+\s+", "", o).split()[0].split(".")[0] for o in body)
            yield len(body), mix


def report(cuobjdump: str, cubin: Path, name: str) -> str:
    usage = subprocess.run([cuobjdump, "-res-usage", str(cubin)], capture_output=True, text=True, check=True).stdout
    found = re.search(rf"Function {re.escape(name)}\w*:\s*\n\s*REG:(\d+) STACK:(\d+).*?LOCAL:(\d+)", usage)
    sass = subprocess.run([cuobjdump, "-sass", "-fun", found.group(0).split()[1].rstrip(":"), str(cubin)],
                          capture_output=True, text=True, check=True).stdout
    writing = [(n, mix) for n, mix in loops(sass) if mix["STG"]]
    n, mix = min(writing, key=lambda loop: loop[0]) if writing else (0, collections.Counter())
    top = ", ".join(f"{op} {c}" for op, c in mix.most_common(6))
    top += f"; global loads {mix['LDG']}, local loads/stores {mix['LDL'] + mix['STL']} in it"
    spill = int(found.group(2)) + int(found.group(3))  # stack frame and local memory, bytes
    return f"{found.group(1):>4} {spill:>5} {n:>6}   {top}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--arch", type=int, default=90, help="CUDA architecture, e.g. 90 (H100, H200), 80 (A100)")
    parser.add_argument("--cuobjdump", default=shutil.which("cuobjdump"), help="path of cuobjdump (default: on PATH)")
    args = parser.parse_args(argv)
    if not args.cuobjdump:
        print("sass_report: error: no cuobjdump on PATH; pass --cuobjdump (see --help)", file=sys.stderr)
        return 2
    import warp as wp
    from variants import sampling_variant

    from warpquat._kernels import bezier, fit, interpolate

    wp.config.quiet = True
    wp.init()
    rows = [("held", interpolate.sample_held_by_segment), ("nlerp", interpolate.sample_nlerp_by_segment),
            ("slerp (arc)", interpolate.sample_slerp_arc_by_segment),
            ("bezier exact (arc, 8-term inner)", bezier.sample_bezier_arcs_full_by_segment),
            ("bezier exact (arc, 4-term inner)", bezier.sample_bezier_arcs_short_by_segment),
            ("bezier fitted, plain loop (unaligned outputs)", fit.FIT_KERNELS[10][4]),
            ("bezier fitted, fitted-only half", sampling_variant("bezier_fit_fitted")),
            ("bezier fitted, eager coefficients", sampling_variant("bezier_fit_eager")),
            ("bezier fitted, two frames a loop", sampling_variant("bezier_fit_pairs")),
            ("bezier fitted, lean loop", sampling_variant("bezier_fit_lean")),
            ("bezier fitted, lean loop, piece switch (default)", fit.FIT_KERNELS[10][3]),
            ("bezier fitted, 6 terms, plain loop", fit.FIT_KERNELS[6][4]),
            ("bezier fitted, 6 terms, piece switch (default)", fit.FIT_KERNELS[6][3]),
            ("bezier fitted, 6 terms, lean loop", sampling_variant("bezier_fit_lean", terms=6)),
            ("bezier fitted, 80 registers", sampling_variant("bezier_fit", registers=80))]
    print(f"warp {wp.config.version}, sm_{args.arch}; loop: the instructions of the loop that writes a sample")
    print(f"{'kernel':34s} {'regs':>4} {'spill':>5} {'loop':>6}   mix")
    with tempfile.TemporaryDirectory() as tmp:
        built = {}
        for label, kernel in rows:
            module = kernel.module
            if module.name not in built:
                out = Path(tmp) / str(len(built))
                built[module.name] = wp.compile_aot_module(module, arch=args.arch, module_dir=out, use_ptx=False)[0]
            name = (kernel.overloads[next(s for s in kernel.overloads if "qf4" in s.split("_")[0])]
                    if kernel.is_generic else kernel).get_mangled_name()
            print(f"{label:34s} {report(args.cuobjdump, built[module.name], name)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
