"""Small linear algebra summed in a fixed order, so results have the same bits on every CPU.

``A @ B``, ``np.dot`` and ``np.linalg.norm`` of a vector call the BLAS kernel that OpenBLAS picks
for the CPU (``OPENBLAS_CORETYPE``); kernels differ in summation order and in their use of fused
multiply-add, so the last bits of a product differ between, e.g., the Prescott and Haswell kernels
of the same wheel.  Compiled model files must be byte-identical on every machine
(``tests/backends/test_cross_cpu.py``), so everything that reaches them multiplies through these functions:
numpy's elementwise ``*`` and ``+`` are correctly rounded IEEE operations, applied here in a fixed
order.  They are for the 3×3/4×4 algebra of kinematics and short inner products; large products
(inverse dynamics, static optimisation) keep BLAS, whose results no byte comparison depends on.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mul", "apply", "dot", "norm"]


def mul(A, B) -> np.ndarray:
    """Matrix product A·B, batched over leading axes, summed in a fixed order (not BLAS)."""
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    out = A[..., :, 0, None] * B[..., None, 0, :]
    for k in range(1, A.shape[-1]):
        out = out + A[..., :, k, None] * B[..., None, k, :]
    return out


def apply(A, v) -> np.ndarray:
    """Matrix–vector product A·v, batched over leading axes, summed in a fixed order (not BLAS)."""
    A, v = np.asarray(A, dtype=float), np.asarray(v, dtype=float)
    out = A[..., :, 0] * v[..., None, 0]
    for k in range(1, A.shape[-1]):
        out = out + A[..., :, k] * v[..., None, k]
    return out


def dot(a, b) -> np.ndarray:
    """Inner product over the last axis, summed in a fixed order (not BLAS)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def norm(v) -> np.ndarray:
    """Euclidean norm over the last axis, summed in a fixed order (not BLAS)."""
    return np.sqrt(dot(v, v))
