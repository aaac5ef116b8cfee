"""The compiled per-sample steps of the attitude filter and of the AIO observer (numba).

The equations and every reading of the paper behind them are in :mod:`observer.attitude` and
:mod:`observer.aio`; this module holds only their arithmetic, on flat ``float64`` arrays so that a
stream (one call per sample, :class:`observer.aio.AIOObserver`) and a whole flight
(:func:`run_flight`, one compiled loop) execute the very same functions and give the same numbers.

State vector ``s`` (indices below), parameter vector ``p`` (``P_*``), held inputs inside ``s``.
The per-sample functions work on scalars (3-vectors as tuples): no array is allocated or sliced per
sample (small temporary arrays and views cost more than the arithmetic: 2.1 us per IMU sample with
them, measured by ``bench/bench_observer.py``), and they update ``s`` in place.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ------------------------------------------------------------------------------------ state layout
S_Q = 0  # attitude quaternion (w, x, y, z), body FRD -> NED
S_BG = 4  # gyro bias (rad/s, body)
S_WMES = 7  # held attitude correction (rad/s, body)
S_ACC_SUM = 10  # sum of accelerometer samples since the last correction (m/s^2, body)
S_MAG_SUM = 13  # sum of magnetometer samples since the last correction (gauss, body)
S_N_SUM = 16  # number of samples in the sums
S_POS = 17  # position (m, NED)
S_VEL = 20  # velocity (m/s, NED)
S_BA = 23  # accelerometer bias (m/s^2, body)
S_BW = 26  # velocity-estimator bias (m/s, NED)
S_BB = 29  # barometer bias (m, NED down: error of the barometric down-position)
S_DBB = 30  # its rate (m/s)
S_ON_GROUND = 31  # flight status used by the observer (1 on the ground, 0 in the air)
S_CANDIDATE_SINCE = 32  # time since which the status network has asked for the other status (s)
S_NET_VB = 33  # held velocity-estimator output (m/s, body FRD)
S_NET_ACC = 36  # held acceleration-estimator output (m/s^2, NED)
S_NET_PG = 39  # held on-ground probability
S_HAVE_NET = 40  # 1 once a network sample has been received
S_ZBARO = 41  # held barometric down-position (m, NED)
S_HAVE_BARO = 42  # 1 once a barometer sample has been received
S_T = 43  # time of the last IMU sample (s)
S_HAVE_T = 44  # 1 once an IMU sample has been processed
N_STATE = 45

# -------------------------------------------------------------------------------- parameter layout
P_A8 = 0  # alpha8: gyro-bias gain on w_mes (1/s)
P_A9 = 1  # alpha9: accelerometer (gravity direction) gain (rad/s)
P_A10 = 2  # alpha10: magnetometer gain (rad/s)
P_N_AVG = 3  # samples averaged per attitude correction
P_HEADING_ONLY = 4  # 1: magnetometer corrects heading only
P_MREF = 5  # reference magnetic field (gauss, NED), 3 values
P_G = 8  # gravity (m/s^2)
P_K0 = 9  # diagonal gains k0..k6, 3 values each
P_K1 = 12
P_K2 = 15
P_K3 = 18
P_K4 = 21
P_K5 = 24
P_K6 = 27
P_ALPHA = 30
P_BETA = 31
P_P_GROUND = 32  # on-ground probability above which the status turns "on the ground"
P_P_AIR = 33  # on-ground probability below which the status turns "in the air"
P_DWELL = 34  # the request must hold this long before the status switches (s)
P_USE_BARO = 35
P_USE_NET_ACC_ATT = 36  # 1: attitude correction subtracts the estimated kinematic acceleration
P_DEAD_RECKONING = 37  # 1: no correction at all (IMU-only dead reckoning)
P_USE_NET_STATUS = 38  # 1: status from the network; 0: stays as initialised
P_BA_AIR_GAIN = 39  # factor of the in-air accelerometer-bias update (1: the paper's; alpha: observable part)
P_PER_SAMPLE = 40  # 1: the gains k0..k6 and beta k5 are per IMU sample (a step of k e), 0: per second
P_BA_COMBINED = 41  # 1: in the air b_a is the bias of the combined acceleration A (both terms)
P_BB_FIRST_ORDER = 42  # 1: the barometer bias is first order (db_b/dt = -beta k5 e_h, no rate state)
N_PARAM = 43


@njit(cache=True, nogil=True)
def rotate(qw, qx, qy, qz, vx, vy, vz):
    """``R(q) v`` for a unit quaternion (w, x, y, z), as a tuple (scalars: no array is made)."""
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (
        vx + qw * tx + (qy * tz - qz * ty),
        vy + qw * ty + (qz * tx - qx * tz),
        vz + qw * tz + (qx * ty - qy * tx),
    )


@njit(cache=True, nogil=True)
def rotate_inverse(qw, qx, qy, qz, vx, vy, vz):
    """``R(q)^T v``."""
    return rotate(qw, -qx, -qy, -qz, vx, vy, vz)


@njit(cache=True, nogil=True)
def cross_unit(ax, ay, az, bx, by, bz):
    """``(a / |a|) x (b / |b|)``; zero when either vector is zero."""
    na = math.sqrt(ax * ax + ay * ay + az * az)
    nb = math.sqrt(bx * bx + by * by + bz * bz)
    if na <= 0.0 or nb <= 0.0:
        return 0.0, 0.0, 0.0
    k = 1.0 / (na * nb)
    return (ay * bz - az * by) * k, (az * bx - ax * bz) * k, (ax * by - ay * bx) * k


@njit(cache=True, nogil=True)
def attitude_step(s, p, dt, accel, gyro, mag, use_acc_kin):
    """One IMU sample of the Mahony filter (:mod:`observer.attitude`): averaging, correction, bias,
    propagation of ``q`` over ``dt`` with the bias-corrected gyro plus the held correction. The
    kinematic acceleration removed from the specific force (when ``use_acc_kin``) is the held
    network output."""
    for i in range(3):
        s[S_ACC_SUM + i] += accel[i]
        s[S_MAG_SUM + i] += mag[i]
    s[S_N_SUM] += 1.0
    qw, qx, qy, qz = s[S_Q], s[S_Q + 1], s[S_Q + 2], s[S_Q + 3]
    if s[S_N_SUM] >= p[P_N_AVG]:
        inv_n = 1.0 / s[S_N_SUM]
        ax, ay, az = s[S_ACC_SUM] * inv_n, s[S_ACC_SUM + 1] * inv_n, s[S_ACC_SUM + 2] * inv_n
        mx, my, mz = s[S_MAG_SUM] * inv_n, s[S_MAG_SUM + 1] * inv_n, s[S_MAG_SUM + 2] * inv_n
        for i in range(3):
            s[S_ACC_SUM + i] = 0.0
            s[S_MAG_SUM + i] = 0.0
        s[S_N_SUM] = 0.0
        # gravity direction: the specific force is R^T (A - g k0), so down = -(f - R^T A)
        kx, ky, kz = 0.0, 0.0, 0.0
        if use_acc_kin:
            kx, ky, kz = rotate_inverse(qw, qx, qy, qz, s[S_NET_ACC], s[S_NET_ACC + 1], s[S_NET_ACC + 2])
        dex, dey, dez = rotate_inverse(qw, qx, qy, qz, 0.0, 0.0, 1.0)
        cax, cay, caz = cross_unit(kx - ax, ky - ay, kz - az, dex, dey, dez)
        # magnetometer: measured and reference field, both in the body frame
        rx, ry, rz = p[P_MREF], p[P_MREF + 1], p[P_MREF + 2]
        if p[P_HEADING_ONLY] > 0.5:
            # horizontal parts in NED (the vertical component of the measured field dropped),
            # taken back to the body frame: the cross product then lies along R^T k0 (yaw only)
            nx, ny, _ = rotate(qw, qx, qy, qz, mx, my, mz)
            mx, my, mz = rotate_inverse(qw, qx, qy, qz, nx, ny, 0.0)
            rx, ry, rz = rotate_inverse(qw, qx, qy, qz, rx, ry, 0.0)
        else:
            rx, ry, rz = rotate_inverse(qw, qx, qy, qz, rx, ry, rz)
        cmx, cmy, cmz = cross_unit(mx, my, mz, rx, ry, rz)
        s[S_WMES] = p[P_A9] * cax + p[P_A10] * cmx
        s[S_WMES + 1] = p[P_A9] * cay + p[P_A10] * cmy
        s[S_WMES + 2] = p[P_A9] * caz + p[P_A10] * cmz
    # bias: d b_g / dt = -alpha8 w_mes
    for i in range(3):
        s[S_BG + i] -= p[P_A8] * s[S_WMES + i] * dt
    # propagation: q <- q (x) exp(1/2 (gyro - b_g + w_mes) dt)
    wx = gyro[0] - s[S_BG] + s[S_WMES]
    wy = gyro[1] - s[S_BG + 1] + s[S_WMES + 1]
    wz = gyro[2] - s[S_BG + 2] + s[S_WMES + 2]
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    angle = rate * dt
    if angle > 0.0:
        k = math.sin(0.5 * angle) / rate
        dw, dx, dy, dz = math.cos(0.5 * angle), wx * k, wy * k, wz * k
        w1 = qw * dw - qx * dx - qy * dy - qz * dz
        x1 = qw * dx + qx * dw + qy * dz - qz * dy
        y1 = qw * dy - qx * dz + qy * dw + qz * dx
        z1 = qw * dz + qx * dy - qy * dx + qz * dw
        nq = math.sqrt(w1 * w1 + x1 * x1 + y1 * y1 + z1 * z1)
        if w1 < 0.0:
            nq = -nq
        s[S_Q] = w1 / nq
        s[S_Q + 1] = x1 / nq
        s[S_Q + 2] = y1 / nq
        s[S_Q + 3] = z1 / nq


@njit(cache=True, nogil=True)
def status_step(s, p, t):
    """Flight status from the held on-ground probability: hysteresis thresholds and a dwell."""
    if p[P_USE_NET_STATUS] < 0.5 or s[S_HAVE_NET] < 0.5:
        return
    pg = s[S_NET_PG]
    on = s[S_ON_GROUND] > 0.5
    wants_other = (pg < p[P_P_AIR]) if on else (pg > p[P_P_GROUND])
    if not wants_other:
        s[S_CANDIDATE_SINCE] = np.nan
        return
    if math.isnan(s[S_CANDIDATE_SINCE]):
        s[S_CANDIDATE_SINCE] = t
    if t - s[S_CANDIDATE_SINCE] >= p[P_DWELL]:
        s[S_ON_GROUND] = 0.0 if on else 1.0
        s[S_CANDIDATE_SINCE] = np.nan


@njit(cache=True, nogil=True)
def _axis_rates(s, p, i, mode, a_imu, v_meas, e_h, have_net, gs, rba):
    """Rates of position, velocity, accelerometer bias (NED) and velocity-estimator bias of one NED
    axis ``i``: ``mode`` 0 dead reckoning, 1 on the ground, 2 in the air (module ``observer.aio``);
    every gain ``k*`` is multiplied by ``gs`` (1 for gains per second, ``1 / dt`` per sample);
    ``rba`` the NED accelerometer bias ``(R b_a)_i`` (removed from the estimator's share too when
    ``P_BA_COMBINED``)."""
    v = s[S_VEL + i]
    if mode == 0:
        return v, a_imu, 0.0, 0.0
    if mode == 1:
        return v, a_imu - gs * p[P_K1 + i] * v, gs * p[P_K0 + i] * v, 0.0
    e_v = 0.0
    acc = a_imu
    if have_net:
        e_v = v + s[S_BW + i] - v_meas
        a_net = s[S_NET_ACC + i]
        if p[P_BA_COMBINED] > 0.5:
            a_net -= rba
        acc = p[P_ALPHA] * a_imu + (1.0 - p[P_ALPHA]) * a_net
    return (
        v - gs * p[P_K2 + i] * e_h,
        acc - gs * p[P_K3 + i] * e_v,
        gs * (p[P_K4 + i] * e_v + p[P_K5 + i] * e_h),
        -gs * p[P_K6 + i] * e_v,
    )


@njit(cache=True, nogil=True)
def observer_step(s, p, dt, accel):
    """Euler step over ``dt`` of the on-ground or in-air observer (:mod:`observer.aio`), with the
    attitude already propagated, the IMU sample's specific force ``accel`` and the held network
    and barometer inputs. Gains per sample (``P_PER_SAMPLE``): each correction ``k e`` is applied
    once per IMU sample whatever ``dt``, the kinematic terms (``V``, ``A``, ``d_b``) still over
    ``dt`` (module ``observer.aio``)."""
    gs = 1.0
    if p[P_PER_SAMPLE] > 0.5 and dt > 0.0:
        gs = 1.0 / dt
    qw, qx, qy, qz = s[S_Q], s[S_Q + 1], s[S_Q + 2], s[S_Q + 3]
    # accelerometer-derived kinematic acceleration g k0 + R (a_m - b_a)
    ax, ay, az = rotate(qw, qx, qy, qz, accel[0] - s[S_BA], accel[1] - s[S_BA + 1], accel[2] - s[S_BA + 2])
    az += p[P_G]
    if p[P_DEAD_RECKONING] > 0.5:
        mode = 0
    elif s[S_ON_GROUND] > 0.5:
        mode = 1
    else:
        mode = 2
    e_h = 0.0
    if mode == 2 and p[P_USE_BARO] > 0.5 and s[S_HAVE_BARO] > 0.5:
        e_h = s[S_POS + 2] + s[S_BB] - s[S_ZBARO]
    have_net = s[S_HAVE_NET] > 0.5
    vx, vy, vz = rotate(qw, qx, qy, qz, s[S_NET_VB], s[S_NET_VB + 1], s[S_NET_VB + 2])
    # every rate from the state before the step (forward Euler), then the update
    bx, by, bz = rotate(qw, qx, qy, qz, s[S_BA], s[S_BA + 1], s[S_BA + 2])
    rx = _axis_rates(s, p, 0, mode, ax, vx, 0.0, have_net, gs, bx)
    ry = _axis_rates(s, p, 1, mode, ay, vy, 0.0, have_net, gs, by)
    rz = _axis_rates(s, p, 2, mode, az, vz, e_h, have_net, gs, bz)
    dba = rotate_inverse(qw, qx, qy, qz, rx[2], ry[2], rz[2])
    if mode == 2:
        dba = (dba[0] * p[P_BA_AIR_GAIN], dba[1] * p[P_BA_AIR_GAIN], dba[2] * p[P_BA_AIR_GAIN])
    ddbb = -gs * p[P_BETA] * p[P_K5 + 2] * e_h if mode == 2 else 0.0
    dbb = s[S_DBB] if mode == 2 else 0.0
    if p[P_BB_FIRST_ORDER] > 0.5:
        dbb, ddbb = ddbb, 0.0
    for i, r in enumerate((rx, ry, rz)):
        s[S_POS + i] += r[0] * dt
        s[S_VEL + i] += r[1] * dt
        s[S_BA + i] += dba[i] * dt
        s[S_BW + i] += r[3] * dt
    s[S_BB] += dbb * dt
    s[S_DBB] += ddbb * dt


#: length of the state array (the layout above)
N_SLOTS = N_STATE


@njit(cache=True, nogil=True)
def imu_sample(s, p, t, accel, gyro, mag):
    """One IMU (+ magnetometer) sample at time ``t``: status, attitude, then the observer over the
    interval since the previous IMU sample (zero on the first)."""
    dt = t - s[S_T] if s[S_HAVE_T] > 0.5 else 0.0
    s[S_T] = t
    s[S_HAVE_T] = 1.0
    status_step(s, p, t)
    use_acc = (
        p[P_USE_NET_ACC_ATT] > 0.5
        and s[S_HAVE_NET] > 0.5
        and s[S_ON_GROUND] < 0.5
        and p[P_DEAD_RECKONING] < 0.5
    )
    attitude_step(s, p, dt, accel, gyro, mag, use_acc)
    observer_step(s, p, dt, accel)


@njit(cache=True, nogil=True)
def network_sample(s, v_body, acc_ned, p_ground):
    """Hold one network output until the next."""
    for i in range(3):
        s[S_NET_VB + i] = v_body[i]
        s[S_NET_ACC + i] = acc_ned[i]
    s[S_NET_PG] = p_ground
    s[S_HAVE_NET] = 1.0


@njit(cache=True, nogil=True)
def baro_sample(s, z_down):
    """Hold one barometric down-position (m, NED) until the next."""
    s[S_ZBARO] = z_down
    s[S_HAVE_BARO] = 1.0


@njit(cache=True, nogil=True)
def run_flight(s, p, t_imu, accel, gyro, mag, t_net, net_vb, net_acc, net_pg, t_baro, z_baro, out):
    """Every IMU sample of a flight in order, the network and barometer samples with ``t <=`` the
    IMU sample's time held first (as a stream fed in time order, measurements before the IMU sample
    of the same time); ``out[k]`` = the state after IMU sample ``k``."""
    j_net = 0
    j_baro = 0
    n_net = t_net.shape[0]
    n_baro = t_baro.shape[0]
    for k in range(t_imu.shape[0]):
        t = t_imu[k]
        while j_net < n_net and t_net[j_net] <= t:
            network_sample(s, net_vb[j_net], net_acc[j_net], net_pg[j_net])
            j_net += 1
        while j_baro < n_baro and t_baro[j_baro] <= t:
            baro_sample(s, z_baro[j_baro])
            j_baro += 1
        imu_sample(s, p, t, accel[k], gyro[k], mag[k])
        for i in range(N_STATE):
            out[k, i] = s[i]
