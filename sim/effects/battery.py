r"""LiPo battery pack: open-circuit voltage, internal resistance, polarisation, coulomb counting.

The ``battery_sag`` effect.

Model (equivalent circuit of Chen & Rincon-Mora, "Accurate electrical battery model capable of
predicting runtime and I-V performance", IEEE Trans. Energy Conversion 21(2), 2006, reduced to one
RC branch)::

    V_term   = N * E_cell(soc) - R_0 * I - v_rc                 terminal voltage of the pack
    dv_rc/dt = (R_1 * I - v_rc) / (R_1 * C_1)                   polarisation (transient sag)
    dsoc/dt  = -I / (3600 * Q_Ah)                               coulomb counting

``I`` is the pack current (A, positive when discharging), ``N`` the cells in series, ``E_cell`` the
resting (open-circuit) voltage of one cell interpolated linearly in a table over the state of
charge. Discretised exactly for a current held constant over a step ``dt``::

    v_rc(t + dt) = R_1 I + (v_rc(t) - R_1 I) * exp(-dt / (R_1 C_1))
    soc(t + dt)  = clip(soc(t) - I dt / (3600 Q_Ah), 0, 1)

Switched off (``sag_on=False``) the terminal voltage is the constant full-charge value
``N * E_cell(1)`` (12.6 V for 3S): no resistive drop, no polarisation, no discharge curve. The state
of charge still integrates (``battery_step`` does not depend on the switch).

The pack current is the sum of the four ESC currents (:func:`sim.effects.motor.motor_current`) plus
the avionics; the terminal voltage feeds back into the rotor speed through
:func:`sim.effects.motor.commanded_speed`, closing the loop in which sag slows the rotors
(:func:`sim.effects.motor.loaded_bus_voltage` solves it within one step).

Defaults (the paper does not give its battery; a 3S LiPo is an assumption of this testbed)
-----------------------------------------------------------------------------------------
* 3S, 1.5 Ah: a common pack for a ~0.5 kg quadrotor with 5-inch props (assumption).
* Resting cell voltage vs state of charge: the RC-LiPo chart published by Ampow
  ("LiPo voltage chart", blog.ampow.com/lipo-voltage-chart), 4.20 V at 100 % down to 3.27 V at
  0 % in 5 % steps (steep below 10 %, a flat plateau near 3.8 V). Chen & Rincon-Mora fit an
  analytic OCV function to their own polymer Li-ion test cell; the RC chart is used here because
  it is specific to 4.2 V LiPo packs.
* R_0 = 30 mOhm for the pack including leads and connector (about 8-10 mOhm per cell for a
  high-rate 1.5 Ah LiPo; assumption). At the ~8 A of a 0.5 kg hover it sags ~0.25 V.
* R_1 = 15 mOhm, C_1 = 2000 F (tau = 30 s): the short transient branch of Chen & Rincon-Mora has a
  time constant of tens of seconds; the resistance is scaled down for a high-rate pack
  (assumption, to be fitted from logged voltage and current).
* avionics 0.3 A at the pack (Pixhawk 4, receiver, four SFM3000, telemetry: ~3.5 W; assumption).

Implementation: compiled per-sample cores (``*_core``, ``@njit``) over float64 scalars and the
parameters packed once by ``pack_params``; the public functions broadcast, flatten and loop them,
and the simulator's kernel (:mod:`sim.kernel`) calls the same cores inside the step.
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass

import numpy as np

from flightlog.errors import ValidationError

from ..jit import core
from .registry import register_effect

__all__ = [
    "BatteryParams",
    "battery_step",
    "open_circuit_voltage",
    "terminal_voltage",
    "total_current",
]


def _is_finite_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


#: state of charge grid of the OCV table (0 = empty, 1 = full)
LIPO_OCV_SOC: tuple[float, ...] = tuple(i / 20.0 for i in range(21))
#: resting voltage of one LiPo cell (V) at LIPO_OCV_SOC, Ampow RC-LiPo chart (module docstring)
LIPO_OCV_CELL_VOLTAGE: tuple[float, ...] = (
    3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84,
    3.85, 3.87, 3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20,
)  # fmt: skip


@dataclass(frozen=True)
class BatteryParams:
    """LiPo pack parameters (SI units; capacity in Ah as batteries are specified)."""

    cells_in_series: int = 3  # 3S (assumption, module docstring)
    capacity_ah: float = 1.5  # Ah
    internal_resistance: float = 0.030  # ohm, pack R_0 including leads
    ocv_soc: tuple[float, ...] = LIPO_OCV_SOC  # state-of-charge grid, 0..1, increasing
    ocv_cell_voltage: tuple[float, ...] = LIPO_OCV_CELL_VOLTAGE  # V per cell at ocv_soc
    polarisation_resistance: float = 0.015  # ohm, R_1 of the RC branch (0 disables it)
    polarisation_capacitance: float = 2000.0  # F, C_1 of the RC branch
    avionics_current: float = 0.3  # A drawn by everything but the motors
    initial_soc: float = 1.0  # state of charge at the start of a flight

    def __post_init__(self) -> None:
        if not (
            isinstance(self.cells_in_series, numbers.Integral)
            and not isinstance(self.cells_in_series, bool)
            and self.cells_in_series >= 1
        ):
            raise ValidationError(
                f"BatteryParams.cells_in_series: must be an integer >= 1, got {self.cells_in_series!r}"
            )
        for name in ("capacity_ah", "polarisation_capacitance"):
            value = getattr(self, name)
            if not (_is_finite_real(value) and value > 0):
                raise ValidationError(f"BatteryParams.{name}: must be a finite number > 0, got {value!r}")
        for name in ("internal_resistance", "polarisation_resistance", "avionics_current"):
            value = getattr(self, name)
            if not (_is_finite_real(value) and value >= 0):
                raise ValidationError(f"BatteryParams.{name}: must be a finite number >= 0, got {value!r}")
        if not (_is_finite_real(self.initial_soc) and 0.0 <= self.initial_soc <= 1.0):
            raise ValidationError(f"BatteryParams.initial_soc: must be in [0, 1], got {self.initial_soc!r}")
        try:
            soc = np.asarray(self.ocv_soc, dtype=float)
            volt = np.asarray(self.ocv_cell_voltage, dtype=float)
        except (TypeError, ValueError):
            raise ValidationError(
                "BatteryParams.ocv_soc/ocv_cell_voltage: tables must hold numbers"
            ) from None
        if soc.ndim != 1 or soc.shape != volt.shape or soc.size < 2:
            raise ValidationError(
                f"BatteryParams.ocv_soc/ocv_cell_voltage: need two 1-D tables of equal length >= 2, "
                f"got {soc.shape} and {volt.shape}"
            )
        if soc[0] != 0.0 or soc[-1] != 1.0 or np.any(np.diff(soc) <= 0):
            raise ValidationError("BatteryParams.ocv_soc: must increase strictly from 0 to 1")
        if np.any(np.diff(volt) <= 0) or not np.all(np.isfinite(volt)) or volt[0] <= 0:
            raise ValidationError(
                "BatteryParams.ocv_cell_voltage: must be positive and increase strictly with soc"
            )
        # tables given as lists (e.g. rebuilt from flight metadata) are stored as tuples
        object.__setattr__(self, "ocv_soc", tuple(float(x) for x in soc))
        object.__setattr__(self, "ocv_cell_voltage", tuple(float(x) for x in volt))
        object.__setattr__(self, "cells_in_series", int(self.cells_in_series))

    @property
    def full_voltage(self) -> float:
        """Open-circuit pack voltage at full charge (V): cells * E_cell(1), 12.6 V for 3S."""
        return self.cells_in_series * float(self.ocv_cell_voltage[-1])

    @property
    def polarisation_time_constant(self) -> float:
        """R_1 C_1 (s); 0 when the RC branch is disabled."""
        return self.polarisation_resistance * self.polarisation_capacitance


register_effect(
    "battery_sag",
    "dynamics",
    BatteryParams,
    "LiPo terminal voltage: open-circuit voltage vs state of charge, internal-resistance drop and RC "
    "polarisation (off: constant full-charge voltage; state of charge still integrates)",
)


# ---------------------------------------------------------------------------------------------
# compiled cores (one pack per call; parameters packed once by pack_params)
# ---------------------------------------------------------------------------------------------
#: indices into the packed scalars of :func:`pack_params`
P_CELLS, P_CAPACITY, P_R0, P_R1, P_TAU, P_AVIONICS, P_FULL = range(7)


@functools.lru_cache(maxsize=64)
def pack_params(params: BatteryParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(scalars, ocv_soc, ocv_cell_voltage)`` as read-only float64 arrays (``P_*`` indices)."""
    scalars = np.array(
        [
            float(params.cells_in_series),
            params.capacity_ah,
            params.internal_resistance,
            params.polarisation_resistance,
            params.polarisation_time_constant,
            params.avionics_current,
            params.full_voltage,
        ]
    )
    out = (
        scalars,
        np.asarray(params.ocv_soc, dtype=np.float64),
        np.asarray(params.ocv_cell_voltage, dtype=np.float64),
    )
    for arr in out:
        arr.setflags(write=False)
    return out


@core
def ocv_core(soc, prm, table_soc, table_volt):  # pragma: no cover - compiled
    """Open-circuit pack voltage (V) at one state of charge (clipped to 0..1)."""
    s = min(max(soc, 0.0), 1.0)
    return prm[P_CELLS] * interp_core(s, table_soc, table_volt)


@core
def interp_core(x, xp, fp):  # pragma: no cover - compiled
    """``np.interp(x, xp, fp)`` for one finite ``x`` and increasing ``xp``, with NumPy's own
    arithmetic (the same bits): held at the ends, ``fp[j]`` on a node, else
    ``slope (x - xp[j]) + fp[j]`` with ``slope = (fp[j+1] - fp[j]) / (xp[j+1] - xp[j])``."""
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    lo = 0
    hi = n - 1
    while hi - lo > 1:  # xp[lo] <= x < xp[hi]
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    if xp[lo] == x:
        return fp[lo]
    slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo])
    return slope * (x - xp[lo]) + fp[lo]


@core
def terminal_voltage_core(soc, current, v_rc, prm, table_soc, table_volt, sag_on):  # pragma: no cover
    """Terminal voltage (V, >= 0) of one pack; the full-charge voltage when ``sag_on`` is False."""
    if not sag_on:
        return prm[P_FULL]
    v = ocv_core(soc, prm, table_soc, table_volt) - prm[P_R0] * current - v_rc
    return max(v, 0.0)


@core
def battery_step_core(soc, v_rc, current, dt, prm):  # pragma: no cover - compiled
    """``(soc, v_rc)`` after ``dt`` s at a constant pack current (exact for the RC branch)."""
    soc_next = min(max(soc - current * dt / (3600.0 * prm[P_CAPACITY]), 0.0), 1.0)
    tau = prm[P_TAU]
    if tau > 0.0:
        target = prm[P_R1] * current
        v_rc_next = target + (v_rc - target) * math.exp(-dt / tau)
    else:
        v_rc_next = 0.0
    return soc_next, v_rc_next


@core
def _ocv_batch(soc, prm, table_soc, table_volt, out):  # pragma: no cover - compiled
    for k in range(out.shape[0]):
        out[k] = ocv_core(soc[k], prm, table_soc, table_volt)


@core
def _terminal_batch(soc, current, v_rc, prm, table_soc, table_volt, out):  # pragma: no cover - compiled
    for k in range(out.shape[0]):
        out[k] = terminal_voltage_core(soc[k], current[k], v_rc[k], prm, table_soc, table_volt, True)


@core
def _step_batch(soc, v_rc, current, dt, prm, soc_out, v_rc_out):  # pragma: no cover - compiled
    for k in range(soc_out.shape[0]):
        soc_out[k], v_rc_out[k] = battery_step_core(soc[k], v_rc[k], current[k], dt[k], prm)


def _flat(*arrays) -> tuple[tuple[int, ...], list[np.ndarray]]:
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))  # copied below
    return arrs[0].shape, [np.array(a, dtype=np.float64, order="C").reshape(-1) for a in arrs]


def open_circuit_voltage(soc: np.ndarray | float, params: BatteryParams) -> np.ndarray:
    """Open-circuit pack voltage (V) at a state of charge (clipped to 0..1)."""
    shape, (s,) = _flat(soc)
    out = np.empty(s.shape[0])
    _ocv_batch(s, *pack_params(params), out)
    return out.reshape(shape)


def terminal_voltage(
    soc: np.ndarray | float,
    current: np.ndarray | float,
    v_rc: np.ndarray | float,
    params: BatteryParams,
    sag_on: bool = True,
) -> np.ndarray:
    """Pack terminal voltage (V, >= 0): OCV(soc) - R_0 I - v_rc; ``sag_on=False``: full_voltage."""
    shape, (s, i, vrc) = _flat(soc, current, v_rc)
    if not sag_on:
        return np.full(shape, params.full_voltage)
    out = np.empty(s.shape[0])
    _terminal_batch(s, i, vrc, *pack_params(params), out)
    return out.reshape(shape)


def battery_step(
    soc: np.ndarray | float,
    v_rc: np.ndarray | float,
    current: np.ndarray | float,
    dt: float | np.ndarray,
    params: BatteryParams,
) -> tuple[np.ndarray, np.ndarray]:
    """State of charge and polarisation voltage after ``dt`` s at a constant pack current (A)."""
    if np.any(np.asarray(dt) < 0) or not np.all(np.isfinite(dt)):
        raise ValidationError(f"battery_step: time step dt must be finite and >= 0 s, got {dt!r}")
    shape, (s, vrc, i, h) = _flat(soc, v_rc, current, dt)
    soc_out = np.empty(s.shape[0])
    v_rc_out = np.empty(s.shape[0])
    _step_batch(s, vrc, i, h, pack_params(params)[0], soc_out, v_rc_out)
    return soc_out.reshape(shape), v_rc_out.reshape(shape)


def total_current(motor_currents: np.ndarray, params: BatteryParams) -> np.ndarray:
    """Pack current (A): the motor currents summed over the last axis plus the avionics current."""
    return np.sum(np.asarray(motor_currents, dtype=float), axis=-1) + params.avionics_current
