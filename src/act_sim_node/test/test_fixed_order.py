"""fixed_order: the end-effector sim's quaternion norm, the same bits on every CPU.

The golden values are OpenBLAS's AVX-512 `ddot(v, v)` (its SkylakeX kernel, on an AMD EPYC
with AVX-512), the kernel the zoo's training data were made with; the first two vectors below
are ones where a multiply-then-add order (OpenBLAS's AVX2 kernel) gives another last bit.
"""
import math

import numpy as np
import pytest

from act_sim_node.core.fixed_order import _fma_exact, normalized, sum_of_squares

H = float.fromhex
GOLDEN = [  # (vector, ddot(v, v) under the AVX-512 kernel, the plain left-to-right sum)
    ([H("-0x1.d19537e309692p-2"), H("-0x1.fbb918e5cd3f0p-1"), H("0x1.ecb246c7071e5p-5"), H("0x1.571858a941e07p+0")],
     H("0x1.7eb478d91b32fp+1"), H("0x1.7eb478d91b32ep+1")),
    ([H("-0x1.f804fc5039525p-2"), H("-0x1.3daee2d56e58bp-1"), H("0x1.f5992787010aap-2"), H("0x1.6d73c9b1a8b33p-2")],
     H("0x1.fd38450cb6b45p-1"), H("0x1.fd38450cb6b46p-1")),
    ([0.1, 0.2, 0.3, 0.4], H("0x1.3333333333334p-2"), H("0x1.3333333333334p-2")),
]


@pytest.mark.parametrize("vector,fused,plain", GOLDEN)
def test_sum_of_squares_is_the_avx512_kernels_result(vector, fused, plain):
    assert sum_of_squares(vector) == fused
    assert sum(v * v for v in vector) == plain     # the order the AVX2 kernel takes


def test_the_exact_fma_rounds_once():
    # 0.1 * 10 is 1 + 2**-54 exactly; a multiply-then-add rounds that to 1.0 first
    assert _fma_exact(0.1, 10.0, -1.0) == 2.0 ** -54
    assert 0.1 * 10.0 - 1.0 == 0.0
    assert _fma_exact(1e300, 1e300, 0.0) == math.inf and _fma_exact(-1e300, 1e300, 0.0) == -math.inf
    rng = np.random.default_rng(0)
    if hasattr(math, "fma"):           # Python >= 3.13: the library's fma must agree
        for a, b, c in rng.normal(size=(1000, 3)):
            assert _fma_exact(a, b, c) == math.fma(a, b, c)


def test_normalized_is_a_unit_quaternion_in_float64():
    q = normalized(np.array([1.0, 2.0, 3.0, 4.0]))
    assert q.dtype == np.float64 and abs(float(np.sum(q * q)) - 1.0) < 1e-15
    assert np.all(np.isnan(normalized(np.zeros(4))))
