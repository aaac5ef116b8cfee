"""Recursive filters shared by the sensor models, chunk-invariant by construction.

* :func:`iir1` -- first-order sections ``y[k] = b0 x[k] + b1 x[k-1] + a y[k-1]`` per column
  (Gauss-Markov biases, the anemometer lag, PX4's AlphaFilter);
* :func:`sos_filter` -- cascaded biquads in transposed direct form II (the flight controller's
  Butterworth low-pass), ``scipy.signal.sosfilt``'s structure.

Each takes and returns its state, so a signal filtered in pieces gives exactly the numbers of the
whole signal filtered at once. They are compiled with numba, so the per-call overhead stays small
for the one-sample chunks of the in-loop (streaming) sensor models.
"""

from __future__ import annotations

import numpy as np

from ..jit import jit


@jit
def _iir1_kernel(x, b0, b1, a, x_prev, y_prev, y):  # pragma: no cover - compiled
    n, m = x.shape
    for k in range(n):  # row-major: contiguous in memory
        for j in range(m):
            xk = x[k, j]
            yk = b0[j] * xk + b1[j] * x_prev[j] + a[j] * y_prev[j]
            y[k, j] = yk
            x_prev[j] = xk
            y_prev[j] = yk


@jit
def sos_step(sos, z, j, v):  # pragma: no cover - compiled
    """One sample ``v`` of column ``j`` through the cascade (state ``z`` updated in place)."""
    for s in range(sos.shape[0]):
        out = sos[s, 0] * v + z[s, 0, j]
        z[s, 0, j] = sos[s, 1] * v - sos[s, 4] * out + z[s, 1, j]
        z[s, 1, j] = sos[s, 2] * v - sos[s, 5] * out
        v = out
    return v


@jit
def _sos_kernel(x, sos, z, y):  # pragma: no cover - compiled
    n, m = x.shape
    for k in range(n):
        for j in range(m):
            y[k, j] = sos_step(sos, z, j, x[k, j])


def iir1(
    x: np.ndarray, b0: np.ndarray, b1: np.ndarray, a: np.ndarray, state: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """First-order filter of the columns of ``x`` (n, m); ``state = (x_prev, y_prev)`` (m,) each."""
    x = np.asarray(x, dtype=np.float64)  # any strides: the kernel reads rows in place
    m = x.shape[1]
    b0 = np.broadcast_to(np.asarray(b0, dtype=np.float64), (m,)).copy()
    b1 = np.broadcast_to(np.asarray(b1, dtype=np.float64), (m,)).copy()
    a = np.broadcast_to(np.asarray(a, dtype=np.float64), (m,)).copy()
    x_prev, y_prev = state[0].copy(), state[1].copy()
    y = np.empty(x.shape)
    _iir1_kernel(x, b0, b1, a, x_prev, y_prev, y)
    return y, (x_prev, y_prev)


def sos_filter(x: np.ndarray, sos: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Biquad cascade ``sos`` (s, 6) over the columns of ``x`` (n, m); state ``z`` (s, 2, m)."""
    x = np.asarray(x, dtype=np.float64)  # any strides: the kernel reads rows in place
    z = np.array(z, dtype=np.float64)  # a copy: the caller's state is left alone
    y = np.empty(x.shape)
    _sos_kernel(x, np.ascontiguousarray(sos, dtype=np.float64), z, y)
    return y, z


def sos_steady_state(sos: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """State (s, 2, m) of the cascade at rest on the constant input ``x0`` (m,)."""
    from scipy.signal import sosfilt_zi

    return sosfilt_zi(sos)[:, :, None] * np.asarray(x0, dtype=np.float64)[None, None, :]
