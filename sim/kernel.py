r"""The compiled dynamics of one physics step for ``N`` vehicles: :func:`step_dynamics`.

One ``@njit`` function computes, per vehicle, everything that :func:`sim.simulator.dynamics_terms`,
:func:`sim.simulator.bus_voltage` and the battery update compute (the equations are those of
:mod:`sim.simulator` and of each effect module), by calling the compiled cores of the effect
modules on flat float64 arrays:

* :func:`sim.effects.ground_effect.thrust_ratio_core`, :func:`sim.effects.drag.parasitic_drag_core`,
* the rotor table :func:`sim.effects.rotor.table_rotor_forces` (``clamp=True``, see below),
* :mod:`sim.effects.motor` (``esc_duty_core``, ``commanded_speed_core``, ``motor_step_core``,
  ``motor_current_core``, ``reaction_torque_core``, ``loaded_bus_voltage_core``),
* :mod:`sim.effects.battery` (``ocv_core``, ``battery_step_core``),
* :func:`sim.effects.induced_flow.induced_flow_core` and ``baro_core``,
* the extension point's dispatcher, :mod:`sim.effects.extension` (``scale_rotor_loads``,
  ``extra_wrench``, ``air_jet_down``), behind one branch on the packed part ``"extra"``.

Extension point
---------------
A dynamics effect that scales the rotor loads, adds a force or moment (constant, at an offset from
the CoM, rotating with a rotor, from a tethered mass), a downward air jet or mass and inertia is one
module under ``sim/effects/`` that calls :func:`sim.effects.extension.register_kernel_effect`; this
kernel is not edited for it. The combined terms of the enabled ones (``EffectFlags.extra``) are
packed into the last part of the parameter blob (:func:`kernel_params`, ``extra_on``); with none
enabled that part is zeros and no extra floating-point operation runs, so default flights are
bit-identical to a kernel without the extension point (``tests/test_gap_effects.py``). The state
the extension point integrates (blade phases, time, payload) is ``vstate[:, 7:]``
(:data:`N_VSTATE`).

The vectorised path (``dynamics_terms`` along a recorded trajectory) calls this same function with
the ``n`` samples as ``n`` vehicles, so for the same inputs the in-loop and the trajectory values are
the same floating-point operations, bit for bit (no reduction crosses samples).

Rotor table clamp
-----------------
The rotor table covers ``lambda_c = v_axial / (Omega R)`` in ``[table_lambda_min,
table_lambda_max]`` and ``mu = v_inplane / (Omega R)`` in ``[0, table_mu_max]`` (defaults
``[-1, 1]`` and ``[0, 1]``: an axial or edgewise air speed up to the tip speed, ~80 m/s at hover).
Outside it -- rotors turning slower than the air passes them: spinning up from rest or
stopping while the vehicle moves, or idling (~170 rad/s, an 11 m/s tip speed) in a fast descent
or fast forward flight -- the kernel uses the table's values at the nearest grid point instead of
the exact solver that :func:`sim.effects.rotor.rotor_forces` falls back to, and counts those
samples (the return value). For slow rotors the loads, ``~ Omega^2`` times the clamped
coefficient, are then small; an idling rotor in a fast descent (windmilling beyond the table) is
not modelled faithfully, which the count shows. ``Simulator.n_rotor_clamped`` accumulates the
count over a flight. With ``RotorParams.solver == "exact"`` the caller computes the rotor loads
itself and passes them in (flag :data:`ROTOR_GIVEN`, see ``sim.simulator``).

Layout
------
Each output row (one vehicle) has the columns named by :data:`COLUMNS` (offsets ``C_*``, the
anemometer flow last, ``3 A`` wide); frames are MuJoCo's (world z up, body FLU). The per-vehicle
state ``vstate`` (N, 7 or :data:`N_VSTATE`) is ``[Omega_0..3, soc, v_rc, voltage]`` (then the blade
phases of the extension point); with :data:`ADVANCE` the kernel
replaces it by the state after the step (and the voltage used in it).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .effects import battery as battery_fx
from .effects import drag as drag_fx
from .effects import extension as extension_fx
from .effects import ground_effect as ground_fx
from .effects import induced_flow as flow_fx
from .effects import motor as motor_fx
from .effects import rotor as rotor_fx
from .effects.battery import battery_step_core, ocv_core
from .effects.drag import parasitic_drag_core
from .effects.ground_effect import thrust_ratio_core
from .effects.induced_flow import baro_core, induced_flow_core
from .effects.motor import (
    commanded_speed_core,
    loaded_bus_voltage_core,
    motor_current_core,
    motor_step_core,
    reaction_torque_core,
)
from .jit import core, jit

__all__ = [
    "ADVANCE",
    "COLUMNS",
    "ROTOR_GIVEN",
    "SOLVE_VOLTAGE",
    "WITH_FLOW",
    "effect_bits",
    "stepping_bits",
    "kernel_params",
    "n_columns",
    "step_dynamics",
]

# ------------------------------------------------------------------ switches (bits of ``flags``)
ROTOR_INFLOW = 1 << 0
ROTOR_DRAG = 1 << 1
PARASITIC_DRAG = 1 << 2
GROUND_EFFECT = 1 << 3
DOWNWASH = 1 << 4
GROUND_FLOW = 1 << 5
ESC_MAPPING = 1 << 6
MOTOR_LAG = 1 << 7
BATTERY_SAG = 1 << 8
#: compute the induced flow at the anemometers and the barometer disturbance
WITH_FLOW = 1 << 9
#: solve the bus voltage from (soc, v_rc) and the motor load (else vstate[:, 6] is the voltage)
SOLVE_VOLTAGE = 1 << 10
#: write the state after the step into vstate
ADVANCE = 1 << 11
#: the rotor loads are given in the output columns (thrust, torque, h_force, v_ind)
ROTOR_GIVEN = 1 << 12

_EFFECT_BITS = {
    "rotor_inflow": ROTOR_INFLOW,
    "rotor_drag": ROTOR_DRAG,
    "parasitic_drag": PARASITIC_DRAG,
    "ground_effect": GROUND_EFFECT,
    "downwash": DOWNWASH,
    "ground_flow": GROUND_FLOW,
    "esc_mapping": ESC_MAPPING,
    "motor_lag": MOTOR_LAG,
    "battery_sag": BATTERY_SAG,
}


def effect_bits(flags) -> int:
    """The ``flags`` bits of an :class:`sim.simulator.EffectFlags` (or any object with the names)."""
    return sum(bit for name, bit in _EFFECT_BITS.items() if getattr(flags, name))


def stepping_bits(flags) -> int:
    """The bits a simulation loop steps with: the effects of ``flags``, the anemometer flow, the
    solved bus voltage, and the state advanced in place."""
    return effect_bits(flags) | WITH_FLOW | SOLVE_VOLTAGE | ADVANCE


# ------------------------------------------------------------------ output columns
#: (name, width) of the output row, in order; the flow (3 A) comes last
COLUMNS: tuple[tuple[str, int], ...] = (
    ("qpos", 7),
    ("qvel", 6),
    ("command", 4),  # clipped to 0..1
    ("rotor_speed", 4),
    ("wind", 3),
    ("air_velocity", 3),
    ("v_axial", 4),
    ("v_inplane", 4),
    ("hub_height", 4),
    ("ground_ratio", 4),
    ("thrust", 4),
    ("torque", 4),
    ("h_force", 4),
    ("induced_velocity", 4),
    ("rotor_force", 12),
    ("drag_force", 3),
    ("reaction_torque", 4),
    ("gyro_moment", 3),
    ("force", 3),
    ("moment", 3),
    ("motor_current", 4),
    ("battery_current", 1),
    ("commanded_speed", 4),
    ("rotor_speed_next", 4),
    ("torque_coeff", 4),
    ("baro_pressure_disturbance", 1),
    ("voltage", 1),
    ("soc", 1),
    ("v_rc", 1),
    ("soc_next", 1),
    ("v_rc_next", 1),
    ("xfrc", 6),  # world-frame force and moment for xfrc_applied (with the external wrench)
)


def _layout(columns) -> tuple[dict[str, int], int]:
    """The offset of each ``(name, width)`` laid end to end, and the total width."""
    offsets, o = {}, 0
    for name, width in columns:
        offsets[name] = o
        o += width
    return offsets, o


OFFSETS, C_FLOW = _layout(COLUMNS)  # C_FLOW: the induced flow (A, 3), row-major, last

C_QPOS = OFFSETS["qpos"]
C_QVEL = OFFSETS["qvel"]
C_CMD = OFFSETS["command"]
C_OMEGA = OFFSETS["rotor_speed"]
C_WIND = OFFSETS["wind"]
C_AIR = OFFSETS["air_velocity"]
C_VAX = OFFSETS["v_axial"]
C_VIP = OFFSETS["v_inplane"]
C_HUBH = OFFSETS["hub_height"]
C_KG = OFFSETS["ground_ratio"]
C_THRUST = OFFSETS["thrust"]
C_TORQUE = OFFSETS["torque"]
C_H = OFFSETS["h_force"]
C_VIND = OFFSETS["induced_velocity"]
C_RF = OFFSETS["rotor_force"]
C_DRAG = OFFSETS["drag_force"]
C_TAU = OFFSETS["reaction_torque"]
C_GYRO = OFFSETS["gyro_moment"]
C_FORCE = OFFSETS["force"]
C_MOMENT = OFFSETS["moment"]
C_IMOT = OFFSETS["motor_current"]
C_IBAT = OFFSETS["battery_current"]
C_OMC = OFFSETS["commanded_speed"]
C_OMN = OFFSETS["rotor_speed_next"]
C_KQ = OFFSETS["torque_coeff"]
C_BARO = OFFSETS["baro_pressure_disturbance"]
C_VOLT = OFFSETS["voltage"]
C_SOC = OFFSETS["soc"]
C_VRC = OFFSETS["v_rc"]
C_SOCN = OFFSETS["soc_next"]
C_VRCN = OFFSETS["v_rc_next"]
C_XFRC = OFFSETS["xfrc"]


def n_columns(n_anemometers: int) -> int:
    """Width of an output row for ``n_anemometers`` flow sites."""
    return C_FLOW + 3 * n_anemometers


# ------------------------------------------------------------------ recorded columns
#: the kernel columns a recording keeps per step (``sim.simulator._Record``), in order: what the
#: truth stream and the anemometer flow need, and the applied wrench; the record row then holds
#: ``qacc`` (6), the contact flag, the barometer disturbance and the flow (3 A)
RECORDED = (
    "qpos",
    "qvel",
    "command",
    "rotor_speed",
    "wind",
    "air_velocity",
    "thrust",
    "torque",
    "induced_velocity",
    "xfrc",
    "voltage",
    "battery_current",
    "soc",
)
_WIDTH = dict(COLUMNS)
#: kernel column of each recorded column (int64; :func:`record_row`)
RECORD_COLUMNS = np.array(
    [OFFSETS[name] + j for name in RECORDED for j in range(_WIDTH[name])], dtype=np.int64
)
RECORD_COLUMNS.setflags(write=False)
R_OFFSETS, R_QACC = _layout((name, _WIDTH[name]) for name in RECORDED)
R_ON_GROUND = R_QACC + 6
R_BARO = R_QACC + 7
R_FLOW = R_QACC + 8
R_QPOS = R_OFFSETS["qpos"]
R_QVEL = R_OFFSETS["qvel"]
R_CMD = R_OFFSETS["command"]
R_OMEGA = R_OFFSETS["rotor_speed"]
R_WIND = R_OFFSETS["wind"]
R_AIR = R_OFFSETS["air_velocity"]
R_THRUST = R_OFFSETS["thrust"]
R_TORQUE = R_OFFSETS["torque"]
R_VIND = R_OFFSETS["induced_velocity"]
R_XFRC = R_OFFSETS["xfrc"]
R_VOLT = R_OFFSETS["voltage"]
R_IBAT = R_OFFSETS["battery_current"]
R_SOC = R_OFFSETS["soc"]


def record_width(n_anemometers: int) -> int:
    """Width of a recorded row (:data:`RECORDED`, qacc, contact flag, barometer, flow)."""
    return R_FLOW + 3 * n_anemometers


@core
def record_row(krow, rrow, cols, with_flow):  # pragma: no cover - compiled
    """Copy the recorded columns ``cols`` (:data:`RECORD_COLUMNS`) of the kernel row ``krow``
    into the record row ``rrow``; with ``with_flow`` also the barometer disturbance and the flow
    (a loop that leaves the flow out fills them in later, :func:`flow_into_row`)."""
    for j in range(cols.shape[0]):
        rrow[j] = krow[cols[j]]
    if with_flow:
        rrow[R_BARO] = krow[C_BARO]
        for j in range(krow.shape[0] - C_FLOW):
            rrow[R_FLOW + j] = krow[C_FLOW + j]


# ------------------------------------------------------------------ packed vehicle parameters
# layout of ``scalars``
S_RHO, S_RADIUS, S_KQ_STATIC, S_MIN_HUB, S_J = range(5)
S_ROTOR_POS = 5  # (4, 3)
S_SPIN = 17  # (4,)
N_SCALARS = 21

#: lowest hub height used for ground effect (m): the hub never goes below the floor in practice
MIN_HUB_HEIGHT = 1e-3


#: the parts of the packed parameter blob, in order (:func:`kernel_params`)
PARTS = (
    "scalars",
    "motor",
    "battery",
    "battery_soc",
    "battery_volt",
    "ground",
    "drag",
    "flow",
    "anem_pos",
    "rotor_pos",
    "flow_geo",
    "s_nodes",
    "mu_nodes",
    "boundary",
    "coeffs",
    "limits",
    "h_static",
    "table_scalars",
    "extra",
)
(
    P_SCALARS,
    P_MOTOR,
    P_BATTERY,
    P_BATTERY_SOC,
    P_BATTERY_VOLT,
    P_GROUND,
    P_DRAG,
    P_FLOW,
    P_ANEM,
    P_ROTOR_POS,
    P_GEO,
    P_S_NODES,
    P_MU_NODES,
    P_BOUNDARY,
    P_COEFFS,
    P_LIMITS,
    P_H_STATIC,
    P_TABLE_SCALARS,
    P_EXTRA,
) = range(len(PARTS))

#: width of the per-vehicle state ``vstate``: rotor speeds (4), soc, v_rc, voltage, then the
#: extension point's (:mod:`sim.effects.extension`) blade phases (4, from :data:`VS_PHASE`), time
#: since reset (:data:`VS_TIME`, advanced only while an extension effect is on) and the tethered
#: payload's position and velocity (6, from :data:`VS_PAY`)
N_VSTATE = 18
VS_PHASE = extension_fx.VS_PHASE
VS_TIME = extension_fx.VS_TIME
VS_PAY = extension_fx.VS_PAY


#: the effects whose switches travel in the packed flow parameters (:func:`kernel_params`)
FLOW_SWITCHES = ("inflow_skew", "airframe_flow")


def flow_switches(flags) -> tuple[bool, ...]:
    """The :data:`FLOW_SWITCHES` of an :class:`sim.simulator.EffectFlags`, for :func:`kernel_params`."""
    return tuple(bool(getattr(flags, name)) for name in FLOW_SWITCHES)


@functools.lru_cache(maxsize=32)
def kernel_params(
    vehicle, flow_on: tuple[bool, ...] = (True, True), extra_on: tuple[str, ...] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """Pack a :class:`~sim.vehicle.VehicleParams` once into ``(blob, offsets)`` for the kernel.

    ``blob`` is one read-only float64 array holding, one after the other, the parts named by
    :data:`PARTS` (the packed parameters of each effect module, the anemometer and rotor positions
    (FLU), the flow geometry of :func:`sim.effects.induced_flow.flow_geometry`, and the rotor
    table with ``radius, thrust_static, torque_static`` of
    :func:`sim.effects.rotor.table_rotor_forces`, placeholders when
    ``vehicle.rotor.solver == "exact"``); ``offsets`` (int64) holds each part's ``[start, end)``
    and, last, the number of anemometers. Two arguments keep the kernel's call cheap.
    ``flow_on`` switches :data:`FLOW_SWITCHES` (:func:`flow_switches`), packed with the flow
    parameters (:func:`sim.effects.induced_flow.pack_params`). ``extra_on`` names the enabled
    effects of the extension point (:func:`sim.effects.extension.enabled`, ``EffectFlags.extra``),
    whose combined terms are the last part, ``"extra"`` (:func:`sim.effects.extension.pack`).
    """
    rp = vehicle.rotor
    ct0, cq0 = rotor_fx.static_coefficients(rp)
    kq_static = cq0 * vehicle.rho * rp.diameter**5 / (2.0 * np.pi) ** 2
    scalars = np.zeros(N_SCALARS)
    scalars[S_RHO] = vehicle.rho
    scalars[S_RADIUS] = rp.radius
    scalars[S_KQ_STATIC] = kq_static
    scalars[S_MIN_HUB] = MIN_HUB_HEIGHT
    scalars[S_J] = vehicle.motor.rotor_inertia
    scalars[S_ROTOR_POS : S_ROTOR_POS + 12] = np.asarray(vehicle.rotor_positions_flu).reshape(-1)
    scalars[S_SPIN : S_SPIN + 4] = vehicle.spin_array
    anem = np.ascontiguousarray(vehicle.anemometer_positions_flu, dtype=np.float64)
    rot = np.ascontiguousarray(vehicle.rotor_positions_flu, dtype=np.float64)
    geo = flow_fx.flow_geometry(anem, rot, rp.radius)
    bat, bsoc, bvolt = battery_fx.pack_params(vehicle.battery)
    if rp.solver == "table":
        ctx = rotor_fx._table_context(rp)  # noqa: SLF001 - the documented kernel arguments
        table = [*ctx[:6], np.array(ctx[6:9], dtype=np.float64)]
    else:
        table = [np.zeros(4)] * 6 + [np.array([rp.radius, 0.0, 0.0])]
    parts = [
        scalars,
        motor_fx.pack_params(vehicle.motor),
        bat,
        bsoc,
        bvolt,
        ground_fx.pack_params(vehicle.ground_effect),
        drag_fx.pack_params(vehicle.drag),
        flow_fx.pack_params(vehicle.induced_flow, *flow_on),
        anem,
        rot,
        geo,
        *table,
        extension_fx.pack(vehicle, extra_on),
    ]
    flat = [np.asarray(a, dtype=np.float64).reshape(-1) for a in parts]
    offsets = np.zeros(2 * len(flat) + 1, dtype=np.int64)
    o = 0
    for i, a in enumerate(flat):
        offsets[2 * i] = o
        o += a.size
        offsets[2 * i + 1] = o
    offsets[-1] = anem.shape[0]
    blob = np.concatenate(flat)
    blob.setflags(write=False)
    offsets.setflags(write=False)
    return blob, offsets


@jit(inline="always")
def _part(blob, offsets, i):  # pragma: no cover - compiled
    return blob[offsets[2 * i] : offsets[2 * i + 1]]


# ------------------------------------------------------------------ the kernel
@jit
def unpack(blob, offsets):  # pragma: no cover - compiled
    """The parts of a :func:`kernel_params` blob as a tuple of views, in the order of
    :data:`PARTS` (the positions and the flow geometry reshaped), for :func:`step_parts`."""
    n_anem = offsets[offsets.shape[0] - 1]
    scalars = _part(blob, offsets, P_SCALARS)
    motor = _part(blob, offsets, P_MOTOR)
    battery = _part(blob, offsets, P_BATTERY)
    battery_soc = _part(blob, offsets, P_BATTERY_SOC)
    battery_volt = _part(blob, offsets, P_BATTERY_VOLT)
    ground = _part(blob, offsets, P_GROUND)
    drag = _part(blob, offsets, P_DRAG)
    flow = _part(blob, offsets, P_FLOW)
    anem_pos = _part(blob, offsets, P_ANEM).reshape((n_anem, 3))
    rotor_pos = _part(blob, offsets, P_ROTOR_POS).reshape((4, 3))
    flow_geo = _part(blob, offsets, P_GEO).reshape((4, n_anem, flow_fx.N_GEOMETRY))
    s_nodes = _part(blob, offsets, P_S_NODES)
    mu_nodes = _part(blob, offsets, P_MU_NODES)
    boundary = _part(blob, offsets, P_BOUNDARY)
    coeffs = _part(blob, offsets, P_COEFFS)
    limits = _part(blob, offsets, P_LIMITS)
    h_static = _part(blob, offsets, P_H_STATIC)
    table_scalars = _part(blob, offsets, P_TABLE_SCALARS)
    extra = _part(blob, offsets, P_EXTRA)
    return (
        scalars,
        motor,
        battery,
        battery_soc,
        battery_volt,
        ground,
        drag,
        flow,
        anem_pos,
        rotor_pos,
        flow_geo,
        s_nodes,
        mu_nodes,
        boundary,
        coeffs,
        limits,
        h_static,
        table_scalars,
        extra,
    )


@jit
def work_size(n_anem):  # pragma: no cover - compiled
    """Length of the scratch array :func:`step_parts` needs for ``n_anem`` anemometers."""
    return 69 + 3 * n_anem + 4 * (n_anem + 10) + 9


@core
def flow_into_row(
    parts, with_flow, downwash_on, gflow_on, vind, air, height, down, row, c_flow, c_baro, flow_out,
    flow_scratch,
):  # pragma: no cover - compiled  # fmt: skip
    """Step 7 of the kernel for one row: the induced flow at the anemometers (FLU, into
    ``row[c_flow:]``) and the barometer disturbance (``row[c_baro]``) from the rotors' induced
    velocities ``vind`` (4,), the body air velocity ``air`` (3,), the CoM ``height`` and the world's
    down axis in the body ``down`` (3,); zero when ``with_flow`` is off or no rotor induces any
    flow. The flow feeds nothing back into the dynamics, so a loop may evaluate it later from the
    recorded row (:func:`sim.loop.fill_flow`, record columns ``R_FLOW``, ``R_BARO``)."""
    scalars = parts[P_SCALARS]
    flow = parts[P_FLOW]
    anem_pos = parts[P_ANEM]
    n_anem = anem_pos.shape[0]
    spinning_flow = False
    for k in range(4):
        if vind[k] != 0.0:
            spinning_flow = True
    if with_flow and (spinning_flow or flow[flow_fx.P_AIRFRAME_ON] != 0.0):
        induced_flow_core(
            anem_pos,
            parts[P_ROTOR_POS],
            parts[P_GEO],
            vind,
            air,
            height,
            down,
            scalars[S_RADIUS],
            flow,
            downwash_on,
            gflow_on,
            flow_out,
            flow_scratch,
        )
        for j in range(n_anem):
            for c in range(3):
                row[c_flow + 3 * j + c] = flow_out[j, c]
        row[c_baro] = baro_core(height, vind, scalars[S_RHO], flow) if gflow_on else 0.0
    else:
        for j in range(3 * n_anem):
            row[c_flow + j] = 0.0
        row[c_baro] = 0.0


@core
def step_parts(
    parts, flags, dt, qpos, rot_wb, qvel, vstate, command, wind, external, out, row0, xfrc, work
):  # pragma: no cover - compiled
    """:func:`step_dynamics` on unpacked parameters (:func:`unpack`) with a caller's scratch array
    ``work`` (:func:`work_size`): a loop over many steps unpacks and allocates once."""
    scalars = parts[P_SCALARS]
    motor = parts[P_MOTOR]
    battery = parts[P_BATTERY]
    battery_soc = parts[P_BATTERY_SOC]
    battery_volt = parts[P_BATTERY_VOLT]
    ground = parts[P_GROUND]
    drag = parts[P_DRAG]
    anem_pos = parts[P_ANEM]
    s_nodes = parts[P_S_NODES]
    mu_nodes = parts[P_MU_NODES]
    boundary = parts[P_BOUNDARY]
    coeffs = parts[P_COEFFS]
    limits = parts[P_LIMITS]
    h_static = parts[P_H_STATIC]
    table_scalars = parts[P_TABLE_SCALARS]
    extra = parts[P_EXTRA]
    extra_on = extra[extension_fx.X_ON] != 0.0
    n_anem = anem_pos.shape[0]
    radius = table_scalars[0]
    thrust_static = table_scalars[1]
    torque_static = table_scalars[2]
    n = qpos.shape[0]
    for i in range(n):
        for m in range(4):
            if not math.isfinite(command[i, m]):
                return -1
    rotor_on = (flags & ROTOR_GIVEN) == 0
    inflow_on = (flags & ROTOR_INFLOW) != 0
    rdrag_on = (flags & ROTOR_DRAG) != 0
    pdrag_on = (flags & PARASITIC_DRAG) != 0
    ground_on = (flags & GROUND_EFFECT) != 0
    downwash_on = (flags & DOWNWASH) != 0
    gflow_on = (flags & GROUND_FLOW) != 0
    esc_on = (flags & ESC_MAPPING) != 0
    lag_on = (flags & MOTOR_LAG) != 0
    sag_on = (flags & BATTERY_SAG) != 0
    with_flow = (flags & WITH_FLOW) != 0
    solve_v = (flags & SOLVE_VOLTAGE) != 0
    advance = (flags & ADVANCE) != 0
    rho = scalars[S_RHO]
    big_r = scalars[S_RADIUS]
    n_q = min(qpos.shape[1], 7)
    # scratch (per call, one allocation)
    n_flow_scratch = 4 * (n_anem + 10)
    r_out = work[0:24].reshape((6, 4))
    r_omega = work[24:28]
    r_vax = work[28:32]
    r_rho = work[32:33]
    r_rho[0] = rho
    r_vip = work[36:40]
    r_kg = work[40:44]
    cmd = work[44:48]
    vind = work[48:52]
    ipx = work[52:56]
    ipy = work[56:60]
    air = work[60:63]
    down = work[63:66]
    drag_f = work[66:69]
    flow_out = work[69 : 69 + 3 * n_anem].reshape((n_anem, 3))
    flow_scratch = work[69 + 3 * n_anem : 69 + 3 * n_anem + n_flow_scratch]
    x_rotor_f = work[69 + 3 * n_anem + n_flow_scratch : 72 + 3 * n_anem + n_flow_scratch]
    x_wrench = work[72 + 3 * n_anem + n_flow_scratch : 78 + 3 * n_anem + n_flow_scratch]
    n_clamped = 0
    for i in range(n):
        row = out[row0 + i]
        for c in range(n_q):
            row[C_QPOS + c] = qpos[i, c]
        for c in range(6):
            row[C_QVEL + c] = qvel[i, c]
        for m in range(4):
            cmd[m] = min(max(command[i, m], 0.0), 1.0)
            row[C_CMD + m] = cmd[m]
            r_omega[m] = vstate[i, m]
            row[C_OMEGA + m] = vstate[i, m]
        soc = vstate[i, 4]
        v_rc = vstate[i, 5]
        row[C_SOC] = soc
        row[C_VRC] = v_rc
        # bus voltage
        if solve_v:
            if sag_on:
                source = ocv_core(soc, battery, battery_soc, battery_volt) - v_rc
                volt = loaded_bus_voltage_core(
                    source, battery[battery_fx.P_R0], r_omega, cmd, battery[battery_fx.P_AVIONICS], motor
                )
            else:
                volt = battery[battery_fx.P_FULL]
        else:
            volt = vstate[i, 6]
        row[C_VOLT] = volt
        # 1. air velocity of the body (R^T (V - V_w)) and of each hub (FLU)
        rx = qvel[i, 0] - wind[i, 0]
        ry = qvel[i, 1] - wind[i, 1]
        rz = qvel[i, 2] - wind[i, 2]
        jet_w = 0.0
        turbulent = False
        gust = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if extra_on:  # the extension point's downward air jet (sim.effects.extension)
            jet_w = extension_fx.air_jet_down(extra, qpos, i, vstate)
            rz = rz + jet_w
            turbulent = jet_w != 0.0 and extra[extension_fx.X_JET_TI] != 0.0
            if turbulent:  # the jet's gusts: lateral at the CoM here, axial per hub below
                gust = extension_fx.jet_gusts(extra, jet_w, vstate, i)
                rx = rx - gust[0]
                ry = ry - gust[1]
        for c in range(3):
            row[C_WIND + c] = wind[i, c]
            air[c] = rx * rot_wb[i, 0, c] + ry * rot_wb[i, 1, c] + rz * rot_wb[i, 2, c]
            row[C_AIR + c] = air[c]
            down[c] = -rot_wb[i, 2, c]  # world -z in body FLU
        wx = qvel[i, 3]
        wy = qvel[i, 4]
        wz = qvel[i, 5]
        height = qpos[i, 2]
        for k in range(4):
            px = scalars[S_ROTOR_POS + 3 * k]
            py = scalars[S_ROTOR_POS + 3 * k + 1]
            pz = scalars[S_ROTOR_POS + 3 * k + 2]
            hx = air[0] + (wy * pz - wz * py)
            hy = air[1] + (wz * px - wx * pz)
            hz = air[2] + (wx * py - wy * px)
            if turbulent:  # the jet's turbulence at this hub (world down, along body z)
                hz = hz + gust[2 + k] * rot_wb[i, 2, 2]
            ipx[k] = hx
            ipy[k] = hy
            v_ip = math.sqrt(hx * hx + hy * hy)
            r_vax[k] = hz
            r_vip[k] = v_ip
            row[C_VAX + k] = hz
            row[C_VIP + k] = v_ip
            # 2. ground effect from the hub height
            hub_h = height - (down[0] * px + down[1] * py + down[2] * pz)
            row[C_HUBH + k] = hub_h
            kg = thrust_ratio_core(max(hub_h, scalars[S_MIN_HUB]) / big_r, ground, ground_on)
            r_kg[k] = kg
            row[C_KG + k] = kg
        # 3. rotors
        if rotor_on:
            n_clamped += rotor_fx.table_rotor_forces(
                s_nodes,
                mu_nodes,
                boundary,
                coeffs,
                limits,
                h_static,
                radius,
                thrust_static,
                torque_static,
                r_omega,
                r_vax,
                r_vip,
                r_rho,
                r_kg,
                inflow_on,
                rdrag_on,
                True,
                r_out,
            )
            for k in range(4):
                row[C_THRUST + k] = r_out[0, k]
                row[C_TORQUE + k] = r_out[1, k]
                row[C_H + k] = r_out[2, k]
                row[C_VIND + k] = r_out[3, k]
        if extra_on:  # the extension point's rotor scales (sim.effects.extension)
            extension_fx.scale_rotor_loads(extra, row, C_THRUST, C_TORQUE)
        fx = 0.0
        fy = 0.0
        fz = 0.0
        mx = 0.0
        my = 0.0
        mz = 0.0
        i_sum = 0.0
        tau_sum = 0.0
        spin_momentum = 0.0
        for k in range(4):
            thrust = row[C_THRUST + k]
            torque = row[C_TORQUE + k]
            h_force = row[C_H + k]
            vind[k] = row[C_VIND + k]
            v_ip = r_vip[k]
            h_scale = -h_force / v_ip if v_ip > 0.0 else 0.0
            f0 = h_scale * ipx[k]
            f1 = h_scale * ipy[k]
            row[C_RF + 3 * k] = f0
            row[C_RF + 3 * k + 1] = f1
            row[C_RF + 3 * k + 2] = thrust
            fx += f0
            fy += f1
            fz += thrust
            px = scalars[S_ROTOR_POS + 3 * k]
            py = scalars[S_ROTOR_POS + 3 * k + 1]
            pz = scalars[S_ROTOR_POS + 3 * k + 2]
            mx += py * thrust - pz * f1
            my += pz * f0 - px * thrust
            mz += px * f1 - py * f0
            # 5. power chain per motor
            w = r_omega[k]
            i_m = motor_current_core(w, cmd[k], volt, motor)
            row[C_IMOT + k] = i_m
            i_sum += i_m
            kq = torque / (w * w) if w > 0.0 else scalars[S_KQ_STATIC]
            row[C_KQ + k] = kq
            w_c = commanded_speed_core(cmd[k], volt, kq, motor, esc_on)
            w_n = motor_step_core(w, w_c, dt, motor, lag_on)
            row[C_OMC + k] = w_c
            row[C_OMN + k] = w_n
            spin = scalars[S_SPIN + k]
            tau = reaction_torque_core((w_n - w) / dt, torque, spin, motor)
            row[C_TAU + k] = tau
            tau_sum += tau
            spin_momentum += spin * w
        i_bat = i_sum + battery[battery_fx.P_AVIONICS]
        row[C_IBAT] = i_bat
        # 4. parasitic drag at the CoM
        if pdrag_on:
            parasitic_drag_core(air, rho, drag, drag_f)
        else:
            drag_f[0] = 0.0
            drag_f[1] = 0.0
            drag_f[2] = 0.0
        # 6. wrench about the CoM (FLU)
        h_rotors = scalars[S_J] * spin_momentum
        gx = -wy * h_rotors
        gy = wx * h_rotors
        row[C_GYRO] = gx
        row[C_GYRO + 1] = gy
        row[C_GYRO + 2] = 0.0
        f_b0 = fx + drag_f[0]
        f_b1 = fy + drag_f[1]
        f_b2 = fz + drag_f[2]
        m_b0 = mx + gx
        m_b1 = my + gy
        m_b2 = mz + 0.0 + tau_sum
        if extra_on:  # the extension point's forces and moments (sim.effects.extension)
            x_rotor_f[0] = fx
            x_rotor_f[1] = fy
            x_rotor_f[2] = fz
            extension_fx.extra_wrench(
                extra, rot_wb, i, qpos, qvel, x_rotor_f, drag_f, r_omega, scalars[S_SPIN : S_SPIN + 4],
                parts[P_ROTOR_POS], vstate, dt, advance, x_wrench,
            )  # fmt: skip
            f_b0 += x_wrench[0]
            f_b1 += x_wrench[1]
            f_b2 += x_wrench[2]
            m_b0 += x_wrench[3]
            m_b1 += x_wrench[4]
            m_b2 += x_wrench[5]
        for c in range(3):
            row[C_DRAG + c] = drag_f[c]
        row[C_FORCE] = f_b0
        row[C_FORCE + 1] = f_b1
        row[C_FORCE + 2] = f_b2
        row[C_MOMENT] = m_b0
        row[C_MOMENT + 1] = m_b1
        row[C_MOMENT + 2] = m_b2
        # world wrench with the external force and moment (given FRD -> FLU)
        e0 = f_b0 + external[i, 0]
        e1 = f_b1 - external[i, 1]
        e2 = f_b2 - external[i, 2]
        t0 = m_b0 + external[i, 3]
        t1 = m_b1 - external[i, 4]
        t2 = m_b2 - external[i, 5]
        for c in range(3):
            fw = rot_wb[i, c, 0] * e0 + rot_wb[i, c, 1] * e1 + rot_wb[i, c, 2] * e2
            mw = rot_wb[i, c, 0] * t0 + rot_wb[i, c, 1] * t1 + rot_wb[i, c, 2] * t2
            row[C_XFRC + c] = fw
            row[C_XFRC + 3 + c] = mw
            xfrc[i, c] = fw
            xfrc[i, 3 + c] = mw
        # battery state after the step
        soc_n, v_rc_n = battery_step_core(soc, v_rc, i_bat, dt, battery)
        row[C_SOCN] = soc_n
        row[C_VRCN] = v_rc_n
        # 7. induced flow at the anemometers and the barometer disturbance
        flow_into_row(
            parts, with_flow, downwash_on, gflow_on, vind, air, height, down, row, C_FLOW, C_BARO,
            flow_out, flow_scratch,
        )  # fmt: skip
        if advance:
            for m in range(4):
                vstate[i, m] = row[C_OMN + m]
            vstate[i, 4] = soc_n
            vstate[i, 5] = v_rc_n
            vstate[i, 6] = volt
            if extra_on and vstate.shape[1] > VS_TIME:
                vstate[i, VS_TIME] = vstate[i, VS_TIME] + dt
    return n_clamped


# ------------------------------------------------------------------ the kernel
@jit
def step_dynamics(
    blob, offsets, flags, dt, qpos, rot_wb, qvel, vstate, command, wind, external, out, row0, xfrc
):  # pragma: no cover - compiled
    """Dynamics of one step for ``N`` vehicles (leading axis ``N``), MuJoCo frames.

    ``blob, offsets`` from :func:`kernel_params`, then: ``flags`` the bits of this module, ``dt``
    the step (s), ``qpos`` (N, >= 3) with the CoM position (world, z up) first (the first
    ``min(7, width)`` columns are copied to the output), ``rot_wb`` (N, 3, 3) body FLU -> world,
    ``qvel`` (N, 6) world velocity then body rates (FLU), ``vstate`` (N, 7) rotor speeds (rad/s),
    soc, v_rc (V), bus voltage (V, an input without :data:`SOLVE_VOLTAGE`), ``command`` (N, 4) ESC
    commands (clipped to 0..1 here), ``wind`` (N, 3) world wind, ``external`` (N, 6) extra force
    and moment in body FRD, ``out`` (>= row0 + N, >= n_columns) the output rows, vehicle ``i``
    writing row ``row0 + i`` (the loops pass a scratch array and keep :data:`RECORDED`),
    ``xfrc`` (N, 6) the world force and moment to apply (MuJoCo's ``xfrc_applied`` row).

    Returns the number of rotor samples clamped to the table's grid, or -1 (and writes nothing)
    when a command is not finite.
    """
    parts = unpack(blob, offsets)
    work = np.empty(work_size(offsets[offsets.shape[0] - 1]))
    return step_parts(
        parts, flags, dt, qpos, rot_wb, qvel, vstate, command, wind, external, out, row0, xfrc, work
    )
