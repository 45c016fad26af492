#!/usr/bin/env python3
"""Does core/fixed_order.py's sum of squares give this machine's BLAS `ddot(v, v)`, bit for bit?

The end-effector sim normalises two quaternions per control step with `fixed_order.normalized`
(no BLAS): a fused multiply-add accumulation, the order of OpenBLAS's AVX-512 (SkylakeX)
kernel, which made the zoo's training data. This prints which OpenBLAS kernel numpy runs here
and how many of `--count` random length-4 vectors (half of them near-unit quaternions) agree
with it under three orders: fused (fixed_order), plain left to right, pairwise.

    source env.sh
    python scripts/check_fixed_order.py                       # this machine's own kernel
    OPENBLAS_CORETYPE=Haswell python scripts/check_fixed_order.py   # by hand: the AVX2 kernel

Expected: SkylakeX agrees with fused on every vector; Haswell with plain on every vector.
"""
import argparse
import ctypes
import glob
import os
import sys

import numpy as np

from act_sim_node.core.fixed_order import sum_of_squares


def openblas_core() -> str:
    """The kernel family numpy's bundled OpenBLAS runs here (e.g. SkylakeX, Haswell)."""
    libs = glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "*openblas*.so*"))
    for lib in libs:
        get = getattr(ctypes.CDLL(lib), "scipy_openblas_get_corename64_", None)
        if get is not None:
            get.restype = ctypes.c_char_p
            return get().decode()
    return "unknown (not numpy's bundled OpenBLAS)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=20000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    vectors = rng.normal(size=(args.count, 4))
    half = args.count // 2
    vectors[:half] /= np.sqrt((vectors[:half] ** 2).sum(axis=1))[:, None]
    vectors[:half] += rng.normal(scale=1e-6, size=(half, 4))
    agree = {"fused (fixed_order)": 0, "plain": 0, "pairwise": 0}
    for v in vectors:
        a, b, c, d = (float(x) for x in v)
        blas_value = float(v.dot(v))
        agree["fused (fixed_order)"] += sum_of_squares(v) == blas_value
        agree["plain"] += ((a * a + b * b) + c * c) + d * d == blas_value
        agree["pairwise"] += (a * a + b * b) + (c * c + d * d) == blas_value
    print(f"numpy's OpenBLAS kernel: {openblas_core()}")
    for name, n in agree.items():
        print(f"{name:20s} agrees with ddot on {n} of {args.count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
