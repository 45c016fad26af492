"""Arithmetic in one fixed order, rounded the same on every CPU (no BLAS, no run-time dispatch).

numpy hands `np.linalg.norm` of a float64 vector to BLAS (`ddot`), and OpenBLAS picks its
kernel at run time by the CPU: on this project's machines its AVX-512 kernel (SkylakeX, the
Xeons and the AVX-512 EPYC) accumulates the squares with fused multiply-adds, its AVX2 kernel
(Haswell, an AVX2-only CPU or `OPENBLAS_CORETYPE=Haswell`) with a multiply then an add. The
two differ in the last bit for about a quarter of quaternions, and the end-effector sim
normalises two quaternions every control step, so the scripted demonstrations hashed
differently by CPU (docs/evaluation.md, Determinism).

`sum_of_squares` reproduces the AVX-512 kernel's result for short vectors bit for bit on any
CPU: acc = fma(v[i], v[i], acc) from acc = 0, i = 0, 1, ..., each step rounded once. The
zoo's training data were made with that kernel, so keeping its order keeps them reproducible.
(Checked against OpenBLAS 0.3.x's SkylakeX and Haswell ddot on 20,000 vectors of length 4:
scripts/check_fixed_order.py.)
"""
from __future__ import annotations

import math
from fractions import Fraction
from typing import Iterable

import numpy as np


def _fma_exact(a: float, b: float, c: float) -> float:
    """a * b + c with one rounding (IEEE 754 fusedMultiplyAdd, round to nearest even), for
    finite floats: the exact rational result, then one correctly rounded conversion
    (int / int true division is correctly rounded in CPython); +-inf where it overflows."""
    exact = Fraction(a) * Fraction(b) + Fraction(c)
    try:
        return float(exact)
    except OverflowError:
        return math.inf if exact > 0 else -math.inf


#: math.fma exists from Python 3.13 on; both are exactly rounded, so both give the same bits.
fma = getattr(math, "fma", _fma_exact)


def sum_of_squares(values: Iterable[float]) -> float:
    """sum(v * v) accumulated left to right with fused multiply-adds from 0.0 (see the module
    docstring): the bits OpenBLAS's AVX-512 `ddot(v, v)` gives, on any CPU. Finite inputs."""
    acc = 0.0
    for v in values:
        v = float(v)
        acc = fma(v, v, acc)
    return acc


def normalized(vector: np.ndarray) -> np.ndarray:
    """vector / ||vector||_2 as float64, the norm from `sum_of_squares` and a correctly
    rounded square root (IEEE 754): what `vector / np.linalg.norm(vector)` gives under the
    AVX-512 BLAS kernel, on every CPU. A zero vector gives NaNs, as numpy does."""
    vector = np.asarray(vector, dtype=np.float64)
    norm = np.float64(math.sqrt(sum_of_squares(vector.tolist())))
    with np.errstate(invalid="ignore", divide="ignore"):
        return vector / norm
