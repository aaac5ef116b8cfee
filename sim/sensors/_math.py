"""Elementwise vector and quaternion helpers shared by the sensor models.

Every function works on arrays with a leading batch axis and uses component-wise arithmetic only
(no matrix products, no reductions over the batch axis), so that a batch of one sample gives
bit-identical numbers to the same sample inside a long batch. The (n, 3) / (n, 4) cases run as
compiled loops over the rows (numba) with the same operations in the same order
as the numpy expressions of the general case. That is what makes the bulk
(whole-flight) and the streaming (in-loop) forms of each sensor agree exactly.

Quaternions are Hamilton, (w, x, y, z), rotating body vectors into the inertial frame:
``v_ned = R(q) v_frd`` with ``R(q) v = v + 2 w (u x v) + 2 u x (u x v)``, ``u = (x, y, z)``.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import jit


@jit
def _cross_rows(a, b, out):  # pragma: no cover - compiled
    sa, sb = a.shape[0] > 1, b.shape[0] > 1
    for k in range(out.shape[0]):
        i = k if sa else 0
        j = k if sb else 0
        ax, ay, az = a[i, 0], a[i, 1], a[i, 2]
        bx, by, bz = b[j, 0], b[j, 1], b[j, 2]
        out[k, 0] = ay * bz - az * by
        out[k, 1] = az * bx - ax * bz
        out[k, 2] = ax * by - ay * bx


@jit
def _rotate_rows(q, v, inverse, out):  # pragma: no cover - compiled
    sv = v.shape[0] > 1
    for k in range(out.shape[0]):
        w = q[k, 0]
        ux, uy, uz = q[k, 1], q[k, 2], q[k, 3]
        if inverse:
            ux, uy, uz = -ux, -uy, -uz
        j = k if sv else 0
        vx, vy, vz = v[j, 0], v[j, 1], v[j, 2]
        tx = 2.0 * (uy * vz - uz * vy)
        ty = 2.0 * (uz * vx - ux * vz)
        tz = 2.0 * (ux * vy - uy * vx)
        out[k, 0] = vx + w * tx + (uy * tz - uz * ty)
        out[k, 1] = vy + w * ty + (uz * tx - ux * tz)
        out[k, 2] = vz + w * tz + (ux * ty - uy * tx)


@jit
def _matvec_rows(m, v, out):  # pragma: no cover - compiled
    for k in range(out.shape[0]):
        x, y, z = v[k, 0], v[k, 1], v[k, 2]
        out[k, 0] = m[0, 0] * x + m[0, 1] * y + m[0, 2] * z
        out[k, 1] = m[1, 0] * x + m[1, 1] * y + m[1, 2] * z
        out[k, 2] = m[2, 0] * x + m[2, 1] * y + m[2, 2] * z


def _rows3(a: np.ndarray) -> np.ndarray | None:
    """``a`` as (n, 3) rows ((3,) as one row) for the compiled kernels; None for other shapes."""
    if a.ndim == 1 and a.shape[0] == 3:
        return a.reshape(1, 3)
    if a.ndim == 2 and a.shape[1] == 3:
        return a
    return None


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of (..., 3) arrays, component by component."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ra, rb = _rows3(a), _rows3(b)
    if ra is not None and rb is not None and max(a.ndim, b.ndim) == 2:
        n = max(ra.shape[0], rb.shape[0])
        if ra.shape[0] in (1, n) and rb.shape[0] in (1, n):
            out = np.empty((n, 3))
            _cross_rows(ra, rb, out)
            return out
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = ay * bz - az * by
    out[..., 1] = az * bx - ax * bz
    out[..., 2] = ax * by - ay * bx
    return out


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product of (..., 3) arrays."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def rotate(q: np.ndarray, v: np.ndarray, inverse: bool = False) -> np.ndarray:
    """``R(q) v`` (body -> inertial) or, with ``inverse``, ``R(q)^T v`` (inertial -> body).

    ``q`` (n, 4) unit quaternions (w, x, y, z); ``v`` (n, 3) or broadcastable (3,).
    """
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    rv = _rows3(v)
    if q.ndim == 2 and q.shape[1] == 4 and rv is not None and rv.shape[0] in (1, q.shape[0]):
        out = np.empty((q.shape[0], 3))
        _rotate_rows(q, rv, bool(inverse), out)
        return out
    w = q[..., 0:1]
    u = q[..., 1:4]
    if inverse:
        u = -u
    v = np.broadcast_to(v, u.shape)
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p * q`` of (..., 4) quaternions (w, x, y, z)."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_from_rotvec(theta: np.ndarray) -> np.ndarray:
    """Unit quaternions (n, 4) of rotation vectors (n, 3) (axis times angle, rad)."""
    angle = np.sqrt(dot(theta, theta))
    half = 0.5 * angle
    # sin(half)/angle, with its limit 1/2 near zero
    small = angle < 1e-8
    scale = np.where(small, 0.5 - angle * angle / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([np.cos(half)[..., None], theta * scale[..., None]], axis=-1)


def canonical_quat(q: np.ndarray) -> np.ndarray:
    """Normalised quaternions with non-negative w."""
    n = np.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2 + q[..., 2] ** 2 + q[..., 3] ** 2)
    sign = np.where(q[..., 0] < 0.0, -1.0, 1.0)
    return q * (sign / n)[..., None]


def slerp(qa: np.ndarray, qb: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical interpolation from ``qa`` (s = 0) to ``qb`` (s = 1), shortest arc, (n, 4)."""
    c = qa[..., 0] * qb[..., 0] + qa[..., 1] * qb[..., 1] + qa[..., 2] * qb[..., 2] + qa[..., 3] * qb[..., 3]
    flip = np.where(c < 0.0, -1.0, 1.0)
    qb = qb * flip[..., None]
    c = np.minimum(c * flip, 1.0)
    theta = np.arccos(c)
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    safe = np.where(near, 1.0, sin_theta)
    wa = np.where(near, 1.0 - s, np.sin((1.0 - s) * theta) / safe)
    wb = np.where(near, s, np.sin(s * theta) / safe)
    q = qa * wa[..., None] + qb * wb[..., None]
    n = np.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2 + q[..., 2] ** 2 + q[..., 3] ** 2)
    return q / n[..., None]


def matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """A constant 3x3 matrix applied to (n, 3) vectors, written out component by component."""
    m = np.asarray(m, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if v.ndim == 2 and v.shape[1] == 3:
        out = np.empty(v.shape)
        _matvec_rows(m, v, out)
        return out
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [
            m[0, 0] * x + m[0, 1] * y + m[0, 2] * z,
            m[1, 0] * x + m[1, 1] * y + m[1, 2] * z,
            m[2, 0] * x + m[2, 1] * y + m[2, 2] * z,
        ],
        axis=-1,
    )


@jit
def sincos(x):  # pragma: no cover - compiled
    """``(sin x, cos x)`` of one angle (libm, compiled)."""
    return math.sin(x), math.cos(x)
