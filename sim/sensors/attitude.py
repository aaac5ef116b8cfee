r"""Flight-controller attitude estimate (400 Hz): a complementary filter on the simulated IMU and mag.

The flight controller's attitude is not the truth: it is estimated from the *simulated* IMU and
magnetometer samples (never from the true attitude) by an explicit complementary filter on SO(3)
(Mahony, Hamel, Pflimlin 2008; the paper's eq. att_model) in the form of PX4's
``attitude_estimator_q`` module, with its default weights ATT_W_ACC = 0.2, ATT_W_MAG = 0.1,
ATT_W_GYRO_BIAS = 0.1 and bias limit 0.05 rad/s. For each IMU sample (gyro ``g_m``, specific
force ``a_m``, latest magnetometer sample ``m_m``), with :math:`\hat R` body -> NED:

.. math::
    \hat k = \hat R^T e_D, \qquad
    c = w_a\, \hat k \times \frac{a_m}{|a_m|}
        \;[\text{only if } 0.9 g < |a_m| < 1.1 g]
      + w_m\, \hat R^T (0, 0, -\epsilon_\psi), \qquad
    \epsilon_\psi = \operatorname{wrap}_\pi\big(\operatorname{atan2}((\hat R m_m)_E,
                    (\hat R m_m)_N) - D\big)

    \hat b \leftarrow \operatorname{clip}(\hat b + w_b\, c\, \Delta t, \pm b_{max})
    \;[\text{only if } |g_m| < 10 \text{ deg/s}], \qquad
    \hat q \leftarrow \hat q \otimes \exp\big(\tfrac12 (g_m + \hat b + c)\Delta t\big)

(``D`` the declination the flight controller is configured with). The filter starts from the first
samples: tilt from the accelerometer (down = ``-a_m / |a_m|``), heading from the horizontal part
of the magnetometer plus the declination (heading 0 without a magnetometer).

The per-sample loop is compiled with numba when it is installed (plain Python otherwise); the
bulk function and the streaming :class:`AttitudeModel` call the same kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightlog import FieldSpec, Stream
from flightlog.errors import ValidationError

from ._math import jit as _jit
from .base import ChunkStore, SensorChunk, params_check


@dataclass(frozen=True)
class AttitudeParams:
    """Complementary-filter parameters (PX4 attitude_estimator_q defaults)."""

    w_accel: float = 0.2  # ATT_W_ACC
    w_mag: float = 0.1  # ATT_W_MAG
    w_gyro_bias: float = 0.1  # ATT_W_GYRO_BIAS
    gyro_bias_max_rad_s: float = 0.05
    spin_rate_max_rad_s: float = 0.175  # bias learning only below 10 deg/s
    accel_gate: float = 0.1  # fuse the accelerometer when | |a| - g | < gate * g
    declination_deg: float = 1.5  # the flight controller's declination parameter
    gravity_mps2: float = 9.80665
    use_mag: bool = True

    def __post_init__(self) -> None:
        params_check(
            self.w_accel >= 0 and self.w_mag >= 0 and self.w_gyro_bias >= 0, "attitude", "weights >= 0"
        )
        params_check(self.gyro_bias_max_rad_s >= 0, "attitude", "gyro_bias_max_rad_s must be >= 0")

    def as_array(self) -> np.ndarray:
        return np.array(
            [
                self.w_accel,
                self.w_mag,
                self.w_gyro_bias,
                self.gyro_bias_max_rad_s,
                self.spin_rate_max_rad_s,
                self.accel_gate,
                math.radians(self.declination_deg),
                self.gravity_mps2,
            ]
        )


@_jit
def _quat_from_frame(nx, ny, nz, ex, ey, ez, dx, dy, dz):  # pragma: no cover - compiled
    """Unit quaternion (w >= 0) of ``R`` (body -> NED) given the NED axes in body coordinates.

    ``R^T`` has the columns north_b, east_b, down_b, so ``R`` has them as rows:
    ``R = [[nx, ny, nz], [ex, ey, ez], [dx, dy, dz]]``.
    """
    r00, r01, r02 = nx, ny, nz
    r10, r11, r12 = ex, ey, ez
    r20, r21, r22 = dx, dy, dz
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        w = 0.25 * s
        x = (r21 - r12) / s
        y = (r02 - r20) / s
        z = (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        w = (r21 - r12) / s
        x = 0.25 * s
        y = (r01 + r10) / s
        z = (r02 + r20) / s
    elif r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        w = (r02 - r20) / s
        x = (r01 + r10) / s
        y = 0.25 * s
        z = (r12 + r21) / s
    else:
        s = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
        w = (r10 - r01) / s
        x = (r02 + r20) / s
        y = (r12 + r21) / s
        z = 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return w / n, x / n, y / n, z / n


@_jit
def _filter_kernel(t, accel, gyro, mag, has_mag, state, prm, q_out):  # pragma: no cover - compiled
    """Run the filter over samples; ``state`` = [qw, qx, qy, qz, bx, by, bz, t_prev, started]."""
    w_acc, w_mag, w_bias, b_max, spin_max, gate, decl, g = (
        prm[0],
        prm[1],
        prm[2],
        prm[3],
        prm[4],
        prm[5],
        prm[6],
        prm[7],
    )
    qw, qx, qy, qz = state[0], state[1], state[2], state[3]
    bx, by, bz = state[4], state[5], state[6]
    t_prev = state[7]
    started = state[8] > 0.5
    for k in range(t.shape[0]):
        ax, ay, az = accel[k, 0], accel[k, 1], accel[k, 2]
        an = math.sqrt(ax * ax + ay * ay + az * az)
        if not started:
            # tilt from the accelerometer, heading from the magnetometer
            if an > 0.0:
                dx, dy, dz = -ax / an, -ay / an, -az / an
            else:
                dx, dy, dz = 0.0, 0.0, 1.0
            if has_mag[k]:
                hx, hy, hz = mag[k, 0], mag[k, 1], mag[k, 2]
            else:
                hx, hy, hz = 1.0, 0.0, 0.0
            proj = hx * dx + hy * dy + hz * dz
            hx, hy, hz = hx - proj * dx, hy - proj * dy, hz - proj * dz
            hn = math.sqrt(hx * hx + hy * hy + hz * hz)
            if hn < 1e-9:  # heading reference along the down axis: pick body x
                hx, hy, hz = 1.0 - dx * dx, -dx * dy, -dx * dz
                hn = math.sqrt(hx * hx + hy * hy + hz * hz)
            nx, ny, nz = hx / hn, hy / hn, hz / hn
            ex, ey, ez = dy * nz - dz * ny, dz * nx - dx * nz, dx * ny - dy * nx
            mw, mx, my, mz = _quat_from_frame(nx, ny, nz, ex, ey, ez, dx, dy, dz)
            if has_mag[k]:  # magnetic north -> true north: rotate by the declination about down
                cw, cz = math.cos(0.5 * decl), math.sin(0.5 * decl)
                qw = cw * mw - cz * mz
                qx = cw * mx - cz * my
                qy = cw * my + cz * mx
                qz = cw * mz + cz * mw
            else:
                qw, qx, qy, qz = mw, mx, my, mz
            bx, by, bz = 0.0, 0.0, 0.0
            started = True
        else:
            dt = t[k] - t_prev
            # estimated down axis in body: R^T e_D
            kx = 2.0 * (qx * qz - qw * qy)
            ky = 2.0 * (qy * qz + qw * qx)
            kz = qw * qw - qx * qx - qy * qy + qz * qz
            cx, cy, cz_ = 0.0, 0.0, 0.0
            if has_mag[k] and w_mag > 0.0:
                mx_, my_, mz_ = mag[k, 0], mag[k, 1], mag[k, 2]
                # R m (body -> NED), north and east components
                tx = 2.0 * (qy * mz_ - qz * my_)
                ty = 2.0 * (qz * mx_ - qx * mz_)
                tz = 2.0 * (qx * my_ - qy * mx_)
                en = mx_ + qw * tx + (qy * tz - qz * ty)
                ee = my_ + qw * ty + (qz * tx - qx * tz)
                err = math.atan2(ee, en) - decl
                while err > math.pi:
                    err -= 2.0 * math.pi
                while err < -math.pi:
                    err += 2.0 * math.pi
                # R^T (0, 0, -err): -err times the down axis in body
                cx -= err * kx * w_mag
                cy -= err * ky * w_mag
                cz_ -= err * kz * w_mag
            if an > 0.0 and abs(an - g) < gate * g:
                ux, uy, uz = ax / an, ay / an, az / an
                cx += (ky * uz - kz * uy) * w_acc
                cy += (kz * ux - kx * uz) * w_acc
                cz_ += (kx * uy - ky * ux) * w_acc
            gx, gy, gz = gyro[k, 0], gyro[k, 1], gyro[k, 2]
            spin = math.sqrt(gx * gx + gy * gy + gz * gz)
            if spin < spin_max:
                bx = min(max(bx + cx * w_bias * dt, -b_max), b_max)
                by = min(max(by + cy * w_bias * dt, -b_max), b_max)
                bz = min(max(bz + cz_ * w_bias * dt, -b_max), b_max)
            rx, ry, rz = gx + bx + cx, gy + by + cy, gz + bz + cz_
            # q <- q * exp(0.5 * rate * dt)
            ang = math.sqrt(rx * rx + ry * ry + rz * rz) * dt
            if ang > 1e-12:
                s = math.sin(0.5 * ang) / (ang / dt)
                dw, dxq, dyq, dzq = math.cos(0.5 * ang), rx * s, ry * s, rz * s
            else:
                dw, dxq, dyq, dzq = 1.0, 0.5 * rx * dt, 0.5 * ry * dt, 0.5 * rz * dt
            nw = qw * dw - qx * dxq - qy * dyq - qz * dzq
            nx_ = qw * dxq + qx * dw + qy * dzq - qz * dyq
            ny_ = qw * dyq - qx * dzq + qy * dw + qz * dxq
            nz_ = qw * dzq + qx * dyq - qy * dxq + qz * dw
            n = math.sqrt(nw * nw + nx_ * nx_ + ny_ * ny_ + nz_ * nz_)
            if nw < 0.0:
                n = -n
            qw, qx, qy, qz = nw / n, nx_ / n, ny_ / n, nz_ / n
        t_prev = t[k]
        q_out[k, 0] = qw
        q_out[k, 1] = qx
        q_out[k, 2] = qy
        q_out[k, 3] = qz
    state[0], state[1], state[2], state[3] = qw, qx, qy, qz
    state[4], state[5], state[6] = bx, by, bz
    state[7] = t_prev
    state[8] = 1.0 if started else 0.0


class AttitudeModel:
    """Streaming form of the attitude filter; :func:`simulate_attitude` is the bulk form."""

    sensor = "attitude"
    stream_name = "attitude"
    specs = {"q": FieldSpec("1", "body->ned", "quat")}

    def __init__(self, params: AttitudeParams | None = None):
        self.params = params or AttitudeParams()
        self._prm = self.params.as_array()
        self._state = np.zeros(9)
        self._mag_t = np.empty(0)
        self._mag = np.empty((0, 3))
        self._store = ChunkStore()

    def reserve(self, samples: int) -> None:
        """Room for ``samples`` estimates (one per IMU sample) in all."""
        self._store.reserve(samples)

    @property
    def gyro_bias(self) -> np.ndarray:
        """Current gyro-bias estimate (added to the gyro), rad/s."""
        return self._state[4:7].copy()

    def step(
        self,
        t: float,
        accel: np.ndarray,
        gyro: np.ndarray,
        mag_t: float | None = None,
        mag_field: np.ndarray | None = None,
    ) -> SensorChunk:
        """One IMU sample (and the magnetometer sample that arrived with it, if any)."""
        return self.feed(t, accel, gyro, mag_t, mag_field)

    def feed(
        self,
        t: np.ndarray,
        accel: np.ndarray,
        gyro: np.ndarray,
        mag_t: np.ndarray | None = None,
        mag_field: np.ndarray | None = None,
    ) -> SensorChunk:
        """Filter IMU samples ``(t, accel, gyro)``; ``mag_*``: magnetometer samples since the last call."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        accel = np.asarray(accel, dtype=np.float64).reshape(t.size, 3)
        gyro = np.asarray(gyro, dtype=np.float64).reshape(t.size, 3)
        if mag_t is not None and self.params.use_mag:
            mag_t = np.atleast_1d(np.asarray(mag_t, dtype=np.float64))
            self._mag_t = np.concatenate([self._mag_t, mag_t])
            self._mag = np.concatenate(
                [self._mag, np.asarray(mag_field, dtype=np.float64).reshape(mag_t.size, 3)]
            )
        if t.size == 0:
            return SensorChunk(t, {"q": np.empty((0, 4))})
        idx = np.searchsorted(self._mag_t, t, side="right") - 1
        has_mag = idx >= 0
        mag = self._mag[np.maximum(idx, 0)] if self._mag_t.size else np.zeros((t.size, 3))
        if self._mag_t.size:  # keep the latest sample for the next call
            self._mag_t, self._mag = self._mag_t[-1:], self._mag[-1:]
        q = np.empty((t.size, 4))
        _filter_kernel(t, accel, gyro, np.ascontiguousarray(mag), has_mag, self._state, self._prm, q)
        self._store.append({"t": t, "q": q})
        return SensorChunk(t, {"q": q})

    def stream(self) -> Stream:
        """All estimates so far as the ``attitude`` stream."""
        if not len(self._store):
            raise ValidationError("attitude: no IMU sample fed")
        cols = self._store.columns()
        return Stream("attitude", cols["t"], {"q": cols["q"]}, self.specs)


def simulate_attitude(imu: Stream, mag: Stream | None = None, params: AttitudeParams | None = None) -> Stream:
    """The ``attitude`` stream (on the IMU's clock) from simulated ``imu`` and ``mag`` streams."""
    for need in ("accel", "gyro"):
        if need not in imu:
            raise ValidationError(f"attitude: stream '{imu.name}' has no field '{need}'")
    model = AttitudeModel(params)
    if mag is not None and "field" not in mag:
        raise ValidationError(f"attitude: stream '{mag.name}' has no field 'field'")
    model.feed(
        imu.t,
        imu["accel"],
        imu["gyro"],
        None if mag is None else mag.t,
        None if mag is None else mag["field"],
    )
    return model.stream()
