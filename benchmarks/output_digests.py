"""SHA-256 of the sampler's outputs over a matrix of options, on the CPU: what a refactor
must leave bit for bit unchanged.

    python3 benchmarks/output_digests.py --write before.json
    # ... refactor ...
    python3 benchmarks/output_digests.py --compare before.json

Each row is one call (method, dtype, slerp_form, bezier_evaluation, handles, block,
density, keys); values and the element-wise algebra have rows too.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import sys

import numpy as np
import warp as wp

import warpquat as wq
from warpquat import reference as R


def keys_of(kind: str, rng, count: int, joints: int):
    if kind == "wild":
        q = rng.normal(size=(count, joints, 4))
    else:  # smooth: a few degrees a key
        q = np.cumsum(rng.normal(size=(count, joints, 4)) * 0.05, axis=0) + np.array([0.3, -0.2, 0.1, 1.0])
    q[::5] *= -1  # sign flips
    return R.normalize(q)


def digest(array) -> str:
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()[:16]


def rows():
    rng = np.random.default_rng(24)
    count, joints = 40, 37
    key_times = np.cumsum(rng.uniform(0.5, 2.0, size=count))
    for kind in ("wild", "smooth"):
        keys = keys_of(kind, rng, count, joints)
        for density in (0.5, 50):
            frames = int(count * density)
            times = np.sort(rng.uniform(key_times[0] - 1, key_times[-1] + 1, size=frames))
            times[::7] = key_times[rng.integers(0, count, size=times[::7].size)]  # on keys too
            times.sort()
            for method, dtype in itertools.product(wq.METHODS, (np.float32, np.float64)):
                forms = ["auto", "trigonometric"] + (["arc", "polynomial"] if dtype == np.float32 else [])
                evaluations = ["auto", "exact"] + (["fitted"] if dtype == np.float32 and method == "bezier" else [])
                handle_rules = ("time", "shoemake") if method == "bezier" else ("time",)
                for form, evaluation, handles, block in itertools.product(
                    forms if method in ("slerp", "bezier") else ["auto"],
                    evaluations if method == "bezier" else ["auto"], handle_rules, (None, (8, 1))):
                    if evaluation == "fitted" and form not in ("auto", "arc"):
                        continue
                    sampler = wq.Sampler(keys.astype(dtype), key_times, method=method, device="cpu",
                                         slerp_form=form, bezier_evaluation=evaluation, handles=handles, block=block)
                    name = f"{kind} d{density} {method} {np.dtype(dtype).name} {form} {evaluation} {handles} {block}"
                    yield name, digest(sampler(times))
        values = rng.normal(size=(count, joints, 3))
        for method, dtype in itertools.product(wq.VALUE_METHODS, (np.float32, np.float64)):
            out = wq.sample_values(values.astype(dtype), key_times, times, method=method, device="cpu")
            yield f"{kind} values {method} {np.dtype(dtype).name}", digest(out)
    a, b = R.normalize(rng.normal(size=(500, 4))), R.normalize(rng.normal(size=(500, 4)))
    t = rng.uniform(size=500)
    for dtype in (np.float32, np.float64):
        a_, b_, t_ = a.astype(dtype), b.astype(dtype), t.astype(dtype)
        for name, out in (("multiply", wq.multiply(a_, b_)), ("inverse", wq.inverse(a_)), ("log", wq.log(a_)),
                          ("exp", wq.exp(a_)), ("slerp", wq.slerp(a_, b_, t_)), ("nlerp", wq.nlerp(a_, b_, t_)),
                          ("power", wq.power(a_, t_)), ("bisect", wq.bisect(a_, b_)), ("double", wq.double(a_, b_)),
                          ("rotate", wq.rotate_vectors(a_, b_[:, :3])),
                          ("bezier_point", wq.bezier_point(a_, b_, a_, b_, t_))):
            yield f"algebra {name} {np.dtype(dtype).name}", digest(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", metavar="FILE")
    group.add_argument("--compare", metavar="FILE")
    args = parser.parse_args(argv)
    wp.config.quiet = True
    got = dict(rows())
    if args.write:
        with open(args.write, "w") as fh:
            json.dump(got, fh, indent=1)
        print(f"{len(got)} digests written to {args.write}")
        return 0
    with open(args.compare) as fh:
        want = json.load(fh)
    changed = [k for k in want if got.get(k) != want[k]]
    missing = [k for k in want if k not in got]
    for k in changed:
        print(f"CHANGED {k}: {want[k]} -> {got.get(k)}")
    print(f"{len(want) - len(changed)} of {len(want)} digests the same; {len(changed)} changed "
          f"({len(missing)} missing)")
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main())
