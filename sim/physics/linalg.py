"""Small dense solves inside compiled kernels."""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True)
def solve6(A, b, out):
    """Solve A·x = b for a 6×6 A by Gaussian elimination with partial pivoting.

    ``A`` and ``b`` are overwritten (they are per-call scratch); the solution goes to ``out``.
    """
    n = 6
    for k in range(n):
        piv = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                piv = i
        if piv != k:
            for j in range(n):
                A[k, j], A[piv, j] = A[piv, j], A[k, j]
            b[k], b[piv] = b[piv], b[k]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            f = A[i, k] * inv
            if f != 0.0:
                for j in range(k, n):
                    A[i, j] -= f * A[k, j]
                b[i] -= f * b[k]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= A[i, j] * out[j]
        out[i] = s / A[i, i]
