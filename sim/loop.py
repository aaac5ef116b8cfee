r"""The compiled flight loop: physics, estimates and the PX4-style controller for ``N`` vehicles.

:class:`sim.simulator.Simulator` steps one physics step per Python call: the dynamics kernel
(:func:`sim.kernel.step_dynamics`), then ``mujoco.mj_step``. A whole flight that way costs a
Python round trip per step for the simulator and another for the controller. This module runs
many steps in one compiled call instead (numba, nopython): for each physics step and each vehicle

1. the truth in PX4's frames (NED / FRD) from MuJoCo's state;
2. the controller's estimates from it (:func:`sim.estimates.estimate_core`, with the error
   processes drawn in Python beforehand, :meth:`sim.estimates.ControllerInputs.errors`);
3. the scripted requests (arm, take off, land) at their times and the setpoint of the step from a
   setpoint table (PX4 ``trajectory_setpoint`` rows, held between their times);
4. the controller (:func:`sim.control.core.controller_step`) giving the ESC commands;

then, for all vehicles at once, the body matrices (``mju_quat2Mat``), the wind, the dynamics kernel
(which writes the recorded rows and ``xfrc_applied``) and one ``mj_step`` of the model holding
every vehicle, and the recorded ``qacc`` and contact flag. MuJoCo's C functions are called
directly from the compiled code through their addresses in ``libmujoco`` (:func:`mujoco_function`),
so a run of steps never returns to Python.

The physics of a step are those of :meth:`Simulator.step`, the same operations in the same order:
:func:`run_commands` (given commands) reproduces a sequence of ``Simulator.step`` calls bit for bit
(``tests/test_loop.py``). The contact flag is computed geometrically -- a foot sphere touching or
below the floor plane before the step, which is when MuJoCo's collision detection of that step
finds the contact (``ncon > 0`` after ``mj_step``) -- because ``ncon`` is not an array field.

Layout of the arrays (leading axis: vehicle ``i``): ``qpos`` (N, 7), ``qvel`` (N, 6), ``qacc`` (N, 6)
are views of ``MjData``'s arrays; ``xfrc`` (N, 6) the vehicles' rows of ``xfrc_applied``; the
records ``rec`` (N, capacity, width) hold one contiguous record per vehicle: row ``k`` of vehicle
``i`` is its step ``k``, the kernel columns of :data:`sim.kernel.RECORDED`, then ``qacc``, the
contact flag, the barometer disturbance and the anemometer flow (offsets ``sim.kernel.R_*``). The
kernel writes its full rows into a scratch array each step; only the recorded columns are kept
(68 columns against the kernel row's 128 with four anemometers).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import glob
import math
import os
import threading

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from flightlog.errors import ValidationError

from . import kernel as kernel_mod
from .control.core import REQ_ARM, REQ_LAND, REQ_TAKEOFF, controller_step, request
from .effects.wind import wind_at_core
from .estimates import estimate_core
from .jit import core, jit

__all__ = [
    "MODE_FLIGHT",
    "MODE_TAKEOFF",
    "fill_flow",
    "fill_flow_rows",
    "mujoco_function",
    "physics_args",
    "profiler_timers_off",
    "run_commands",
    "run_controlled",
]

#: FlightMode values the loop needs (sim.control.px4.FlightMode)
MODE_TAKEOFF = 2
MODE_FLIGHT = 3

_SQRT_HALF = math.sqrt(0.5)


# ------------------------------------------------------------------ MuJoCo's C functions
@functools.lru_cache(maxsize=1)
def _libmujoco() -> ctypes.CDLL:
    import mujoco

    folder = os.path.dirname(mujoco.__file__)
    names = sorted(glob.glob(os.path.join(folder, "libmujoco.so*"))) + sorted(
        glob.glob(os.path.join(folder, "libmujoco*.dylib"))
    )
    if not names:
        raise ValidationError(f"sim.loop: no libmujoco shared library next to {mujoco.__file__}")
    return ctypes.CDLL(names[-1])


@functools.lru_cache(maxsize=8)
def mujoco_function(name: str) -> int:
    """Address of the MuJoCo C function ``name`` (two pointer arguments, no result:
    ``mj_step(m, d)``, ``mju_quat2Mat(res, quat)``) in the ``libmujoco`` the bindings use."""
    try:
        fn = getattr(_libmujoco(), name)
    except AttributeError as exc:
        raise ValidationError(f"sim.loop: libmujoco has no function {name!r}") from exc
    return int(ctypes.cast(fn, ctypes.c_void_p).value)


_timer_lock = threading.Lock()
_timer_users = 0
_timer_saved: int | None = None


@contextlib.contextmanager
def profiler_timers_off():
    """MuJoCo's profiler timers off while the block runs (restored after the last user leaves).

    The Python bindings install MuJoCo's ``mjcb_time`` callback, so every ``mj_step`` reads the
    clock at each of its profiler timers (``mjData.timer``), about 0.7 us per step on this model
    (measured: 1.81 against 1.11 us per step in the air, 3.60 against 2.85 us on the feet, the
    same loop with the callback set and cleared). The loops need no profile, so they clear the
    callback (a pointer in ``libmujoco``) for their run and put it back; MuJoCo's own numbers do
    not depend on it.
    """
    global _timer_users, _timer_saved
    cb = ctypes.c_void_p.in_dll(_libmujoco(), "mjcb_time")
    with _timer_lock:
        if _timer_users == 0:
            _timer_saved = cb.value
            cb.value = None
        _timer_users += 1
    try:
        yield
    finally:
        with _timer_lock:
            _timer_users -= 1
            if _timer_users == 0:
                cb.value = _timer_saved


@intrinsic
def _call_pp(typingctx, fn, a, b):
    """Call the C function at address ``fn`` as ``void fn(void *a, void *b)`` (addresses as ints)."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        f, pa, pb = args
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p])
        fp = builder.inttoptr(f, fnty.as_pointer())
        builder.call(fp, [builder.inttoptr(pa, i8p), builder.inttoptr(pb, i8p)])
        return context.get_dummy_value()

    return sig, codegen


#: positions in the ``physics`` tuple (:func:`physics_args`) that :func:`_run` reads itself
_P_BLOB, _P_OFFSETS, _P_QPOS = 4, 5, 8


# ------------------------------------------------------------------ one physics step, N vehicles
@core
def _physics_step(
    fn_step,
    fn_q2m,
    m_addr,
    d_addr,
    t,
    parts,
    work,
    bits,
    dt,
    qpos,
    qvel,
    qacc,
    xfrc,
    rot,
    vstate,
    cmd,
    wind,
    ext,
    wind_on,
    wind_t,
    wind_series,
    origin,
    feet,
    foot_radius,
    krows,
    rec,
    kr,
    cols,
    qrel,
):  # pragma: no cover - compiled
    """Simulator.step for every vehicle of the model at once: the kernel writes its rows into
    ``krows`` (N, kernel columns), the recorded columns ``cols`` go to ``rec[i, kr]``; returns the
    clamped-rotor count or -1."""
    n = qpos.shape[0]
    for i in range(n):
        _call_pp(fn_q2m, rot[i].ctypes.data, qpos[i, 3:7].ctypes.data)
        if wind_on:
            wind_at_core(t, wind_t, wind_series[i], wind[i])
    # the kernel sees each vehicle's position relative to its origin (a batch spreads them apart)
    for i in range(n):
        qrel[i, 0] = qpos[i, 0] - origin[i, 0]
        qrel[i, 1] = qpos[i, 1] - origin[i, 1]
        for c in range(2, 7):
            qrel[i, c] = qpos[i, c]
    n_clamped = kernel_mod.step_parts(
        parts, bits, dt, qrel, rot, qvel, vstate, cmd, wind, ext, krows, 0, xfrc, work
    )
    if n_clamped < 0:
        return -1
    for i in range(n):
        kernel_mod.record_row(krows[i], rec[i, kr], cols, False)
    # contact before the step: a foot sphere touching the floor plane (z = 0)
    for i in range(n):
        on = 0.0
        for f in range(feet.shape[0]):
            z = qpos[i, 2] + (
                rot[i, 2, 0] * feet[f, 0] + rot[i, 2, 1] * feet[f, 1] + rot[i, 2, 2] * feet[f, 2]
            )
            if z - foot_radius <= 0.0:
                on = 1.0
        rec[i, kr, kernel_mod.R_ON_GROUND] = on
    _call_pp(fn_step, m_addr, d_addr)
    for i in range(n):
        for c in range(6):
            rec[i, kr, kernel_mod.R_QACC + c] = qacc[i, c]
    return n_clamped


@jit
def fill_flow(fn_q2m, blob, offsets, bits, rows, start, stop):  # pragma: no cover - compiled
    """The induced flow and barometer disturbance of the recorded rows ``[start, stop)``
    (:func:`sim.kernel.flow_into_row` on each row's induced velocities, air velocity, height and
    attitude; the body matrix from ``mju_quat2Mat`` as in the step). The loops step with the
    flow left out (it feeds nothing back) and the simulator fills it in here when the truth is
    read, possibly in another thread: the same numbers as computing it in the step."""
    n_anem = offsets[offsets.shape[0] - 1]
    _fill_flow_core(
        fn_q2m, kernel_mod.unpack(blob, offsets), bits, rows, start, stop, np.empty((3, 3)),
        np.empty(4), np.empty(4), np.empty(3), np.empty(3), np.empty((n_anem, 3)),
        np.empty(4 * (n_anem + 10)),
    )  # fmt: skip


@core
def _fill_flow_core(
    fn_q2m, parts, bits, rows, start, stop, rot, q, vind, air, down, flow_out, scratch
):  # pragma: no cover - compiled
    with_flow = (bits & kernel_mod.WITH_FLOW) != 0
    downwash_on = (bits & kernel_mod.DOWNWASH) != 0
    gflow_on = (bits & kernel_mod.GROUND_FLOW) != 0
    for r in range(start, stop):
        row = rows[r]
        for c in range(4):
            q[c] = row[kernel_mod.R_QPOS + 3 + c]
            vind[c] = row[kernel_mod.R_VIND + c]
        _call_pp(fn_q2m, rot.ctypes.data, q.ctypes.data)
        for c in range(3):
            air[c] = row[kernel_mod.R_AIR + c]
            down[c] = -rot[2, c]
        kernel_mod.flow_into_row(
            parts, with_flow, downwash_on, gflow_on, vind, air, row[kernel_mod.R_QPOS + 2], down, row,
            kernel_mod.R_FLOW, kernel_mod.R_BARO, flow_out, scratch,
        )  # fmt: skip


@core
def _truth_frd(qpos, qvel, i, origin, out):  # pragma: no cover - compiled
    """Position, velocity (NED), q (FRD -> NED, w >= 0) and body rates (FRD) of vehicle ``i``
    into ``out`` (13,): the frame changes of ``Simulator.position_ned`` ... in closed form."""
    out[0] = qpos[i, 1] - origin[i, 1]
    out[1] = qpos[i, 0] - origin[i, 0]
    out[2] = -qpos[i, 2]
    out[3] = qvel[i, 1]
    out[4] = qvel[i, 0]
    out[5] = -qvel[i, 2]
    w, x, y, z = qpos[i, 3], qpos[i, 4], qpos[i, 5], qpos[i, 6]
    qw, qx, qy, qz = -(w + z), -(x + y), y - x, z - w
    s = _SQRT_HALF if qw >= 0.0 else -_SQRT_HALF
    out[6] = qw * s
    out[7] = qx * s
    out[8] = qy * s
    out[9] = qz * s
    out[10] = qvel[i, 3]
    out[11] = -qvel[i, 4]
    out[12] = -qvel[i, 5]


@jit
def _run(physics, k0, n_steps, commands, control, controlled):  # pragma: no cover - compiled
    """The loop of :func:`run_commands` (``controlled`` false: the ``commands`` are applied) and
    of :func:`run_controlled` (``controlled`` true: the ``control`` of each vehicle flies it)."""
    blob, offsets, qpos = physics[_P_BLOB], physics[_P_OFFSETS], physics[_P_QPOS]
    scratch = (
        np.empty((qpos.shape[0], 7)),
        np.empty(kernel_mod.work_size(offsets[offsets.shape[0] - 1])),
        np.empty(13),
        np.empty(13),
        np.empty(4),
        np.empty((qpos.shape[0], kernel_mod.C_FLOW + 3 * offsets[offsets.shape[0] - 1])),
    )
    parts = kernel_mod.unpack(blob, offsets)
    return _run_core(physics, parts, k0, n_steps, commands, control, controlled, scratch)


@core
def _run_core(physics, parts, k0, n_steps, commands, control, controlled, scratch):  # pragma: no cover
    """:func:`_run` on the kernel's unpacked ``parts`` and the ``scratch`` arrays it allocated:
    a core (:mod:`sim.jit`), so the steps pay no reference counting."""
    (
        fn_step, fn_q2m, m_addr, d_addr, blob, offsets, bits, dt, qpos, qvel, qacc, xfrc, rot,
        vstate, cmd, wind, ext, wind_on, wind_t, wind_series, origin, feet, foot_radius, rec, kr0,
        cols,
    ) = physics  # fmt: skip
    n = qpos.shape[0]
    qrel, work, truth, est, c4, krows = scratch
    (
        ctl_blob, ctl_state, est_state, est_delay, est_hold, errors, sp_table, sp_t0, sp_dt, events,
        flags, modes,
    ) = control  # fmt: skip
    total = 0
    for k in range(n_steps):
        t = (k0 + k) * dt
        if not controlled:
            for i in range(n):
                for m in range(4):
                    cmd[i, m] = commands[k, i, m]
        else:
            j = int(math.floor((t - sp_t0) / sp_dt + 1e-9))
            j = min(max(j, 0), sp_table.shape[1] - 1)
            for i in range(n):
                _truth_frd(qpos, qvel, i, origin, truth)
                estimate_core(
                    est_state[i], est_delay, est_hold, truth[0:3], truth[3:6], truth[6:10],
                    truth[10:13], errors[i, k], est,
                )  # fmt: skip
                ev = events[i]
                if flags[i, 0] == 0.0 and t >= ev[0] - 1e-9:
                    request(ctl_blob, ctl_state[i], REQ_ARM, math.nan)
                    flags[i, 0] = 1.0
                if flags[i, 0] != 0.0 and flags[i, 1] == 0.0 and t >= ev[1] - 1e-9:
                    request(ctl_blob, ctl_state[i], REQ_TAKEOFF, ev[3])
                    flags[i, 1] = 1.0
                last = int(flags[i, 2])
                if t >= ev[2] - 1e-9 and (last == MODE_FLIGHT or last == MODE_TAKEOFF):
                    request(ctl_blob, ctl_state[i], REQ_LAND, math.nan)
                mode = controller_step(
                    ctl_blob, ctl_state[i], est[0:3], est[3:6], est[6:10], est[10:13], sp_table[i, j], c4
                )
                flags[i, 2] = mode
                modes[i, k] = mode
                for m in range(4):
                    cmd[i, m] = c4[m]
        r = _physics_step(
            fn_step, fn_q2m, m_addr, d_addr, t, parts, work, bits, dt,
            qpos, qvel, qacc, xfrc, rot, vstate, cmd, wind, ext, wind_on, wind_t, wind_series,
            origin, feet, foot_radius, krows, rec, kr0 + k, cols, qrel,
        )  # fmt: skip
        if r < 0:
            return -(k + 1)
        total += r
    return total


def run_commands(physics, k0, commands) -> int:
    """Step ``commands.shape[0]`` physics steps with given ESC commands (n_steps, N, 4).

    ``physics`` is the tuple of :meth:`sim.simulator.Simulator.loop_physics` (or of a batch).
    Step ``k`` is at time ``(k0 + k) dt`` and writes record row ``k_rec + k`` of each vehicle
    (``physics``). Returns the number of clamped rotor samples, or ``-(k + 1)`` when step ``k`` had
    a non-finite command (nothing of that step is applied).
    """
    with profiler_timers_off():
        return _run_commands(physics, k0, commands)


@jit
def _run_commands(physics, k0, commands):  # pragma: no cover - compiled
    no_control = (
        np.zeros(1), np.zeros((1, 1)), np.zeros((1, 1)), 0, 1, np.zeros((1, 1, 1)),
        np.zeros((1, 1, 1)), 0.0, 1.0, np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1), np.int32),
    )  # fmt: skip
    return _run(physics, k0, commands.shape[0], commands, no_control, False)


def run_controlled(physics, k0, n_steps, control) -> int:
    """``n_steps`` physics steps flown by the controller of each vehicle (module docstring).

    ``control`` is ``(ctl_blob, ctl_state, est_state, est_delay, est_hold, errors, sp_table,
    sp_t0, sp_dt, events, flags, modes)``; per vehicle ``i``: ``ctl_state[i]`` its controller
    state (:mod:`sim.control.core`), ``est_state[i]`` its estimator state and ``errors[i, k]`` the
    estimate errors of step ``k`` (:mod:`sim.estimates`); ``sp_table[i, j]`` the setpoint from
    time ``sp_t0 + j sp_dt`` (the last row is held); ``events[i]`` the times ``[arm, takeoff,
    land]`` and the takeoff height ``target_z`` (NED, NaN for the controller's default);
    ``flags[i]`` ``[armed, took off, last mode]`` (kept between calls). ``modes[i, k]`` receives
    the mode of each step. Returns the clamped-rotor count, or ``-(k + 1)`` when step ``k``
    produced a non-finite command.
    """
    with profiler_timers_off():
        return _run_controlled(physics, k0, n_steps, control)


@jit
def _run_controlled(physics, k0, n_steps, control):  # pragma: no cover - compiled
    return _run(physics, k0, n_steps, np.zeros((0, 1, 4)), control, True)


def physics_args(sim, qpos, qvel, qacc, xfrc, wind_t, wind_series, origin, records, k_rec) -> tuple:
    """The ``physics`` tuple of the loops for a simulator or a batch ``sim`` (its model, data,
    packed kernel parameters, work arrays and feet), the given state views, and the ``records``
    (N, capacity, :func:`sim.kernel.record_width`) whose step ``k_rec`` the first step writes."""
    return (
        mujoco_function("mj_step"),
        mujoco_function("mju_quat2Mat"),
        sim.model._address,  # noqa: SLF001 - MuJoCo's documented raw pointers
        sim.data._address,  # noqa: SLF001
        *sim._kp,  # noqa: SLF001 - the simulator's own state, shared with the loop
        sim._bits & ~kernel_mod.WITH_FLOW,  # noqa: SLF001 - the flow is filled in later
        sim.dt,
        qpos,
        qvel,
        qacc,
        xfrc,
        sim._rot,  # noqa: SLF001
        sim._vstate,  # noqa: SLF001
        sim._cmd,  # noqa: SLF001
        sim._wind,  # noqa: SLF001
        sim._ext,  # noqa: SLF001
        bool(sim._wind_on),  # noqa: SLF001
        wind_t,
        wind_series,
        origin,
        sim._feet_flu,  # noqa: SLF001
        sim._foot_radius,  # noqa: SLF001
        records,
        k_rec,
        kernel_mod.RECORD_COLUMNS,
    )


def fill_flow_rows(sim, rows: np.ndarray, start: int, stop: int) -> None:
    """:func:`fill_flow` for the record ``rows`` of ``sim`` (a simulator or a batch)."""
    fill_flow(mujoco_function("mju_quat2Mat"), *sim._kp, sim._bits, rows, start, stop)  # noqa: SLF001
