"""Rotor labels: the simulator's rotor index against a log's own motor labels and columns.

The simulator numbers rotors in the PX4 quad-x order of its vehicle files (``assets/quadrotor.toml``,
``sim/vehicle.py``): 0 front-right, 1 rear-left, 2 front-left, 3 rear-right. A log numbers its motors
its own way, and the diagnosis must name a rotor as the log does (issue 17: ``m3`` for the
Crazyflie's ``motor.m3``). Each reader says, in its flight's metadata, how the columns of its
``esc`` stream are labelled and where each rotor sits:

* ``metadata["motor_labels"]``: the log's label of each ``esc`` column, in column order;
* ``metadata["motor_layout"]``: the position of each column's rotor on the frame, one of
  ``front-right``, ``rear-left``, ``front-left``, ``rear-right`` (None when the source does not
  say).

The readers that set them (each documents the source of its order): :mod:`flightlog.crazyflie`
(``m1..m4`` = front-right, rear-right, rear-left, front-left, crazyflie-firmware's X mixer),
:mod:`flightlog.neuralfly` (``pwm[0..3]``, taken as PX4 outputs 1-4), :mod:`flightlog.dido`
(``meas_rpm`` columns, order not given by the source, taken as PX4's). PX4 logs
(:mod:`flightlog.ulog`, :mod:`flightlog.px4csv`) and the simulator's own flights need no key:
their columns are PX4 motors 1-4 in quad-x order (PX4 airframe reference "Quadrotor x": motor 1
front-right, 2 rear-left, 3 front-left, 4 rear-right), labelled ``M1..M4`` here.

:func:`rotor_map` puts these together: for each simulator rotor index, the ``esc`` column that
drives it and the log's label of that column. With a vehicle preset, the simulator rotor's
position name comes from the sign of its hub position (``rotor_positions_frd``: x > 0 front,
y > 0 right); without one, the PX4 quad-x order above.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightlog import Flight

#: The simulator's rotor order (PX4 quad-x), position of rotor index 0..3.
SIM_LAYOUT: tuple[str, ...] = ("front-right", "rear-left", "front-left", "rear-right")
#: PX4's motor labels in that order (PX4 airframe reference, "Quadrotor x").
PX4_LABELS: tuple[str, ...] = ("M1", "M2", "M3", "M4")
POSITIONS = frozenset(SIM_LAYOUT)


@dataclass
class RotorMap:
    """Simulator rotor index -> ``esc`` column and the log's label of it."""

    columns: list[int]  # columns[k]: the esc column of simulator rotor k
    labels: list[str]  # labels[k]: the log's own label of simulator rotor k
    positions: list[str | None]  # positions[k]: where simulator rotor k sits
    source: str  # how the mapping was found
    notes: list[str] = field(default_factory=list)

    def label(self, rotor_index: int | None) -> str | None:
        return None if rotor_index is None else self.labels[int(rotor_index)]

    def to_dict(self) -> dict[str, Any]:
        return {
            "columns": list(self.columns),
            "labels": list(self.labels),
            "positions": list(self.positions),
            "source": self.source,
            "notes": list(self.notes),
        }


def _esc_width(flight: Flight) -> int:
    if "esc" not in flight:
        return 0
    esc = flight["esc"]
    for name in ("command", "rpm", "pwm"):
        if name in esc.fields:
            v = np.asarray(esc.fields[name])
            return int(v.reshape(len(esc.t), -1).shape[1])
    return 0


def _sim_positions(vehicle: Any) -> list[str] | None:
    """Position names of the preset's rotors from their hub coordinates (FRD: x front, y right)."""
    if vehicle is None:
        return None
    if isinstance(vehicle, str):
        try:
            from sim.vehicle import load_vehicle

            vehicle = load_vehicle(vehicle)
        except Exception:
            return None
    try:
        pos = np.asarray(vehicle.rotor_positions_frd, float)
    except AttributeError:
        return None
    if pos.shape != (4, 3):
        return None
    names = [f"{'front' if p[0] > 0 else 'rear'}-{'right' if p[1] > 0 else 'left'}" for p in pos]
    return names if len(set(names)) == 4 else None


def log_labels(flight: Flight) -> tuple[list[str], list[str | None], str]:
    """The log's label and rotor position of each ``esc`` column, and where they came from."""
    n = _esc_width(flight)
    meta = flight.metadata
    labels = meta.get("motor_labels")
    layout = meta.get("motor_layout")
    if labels is not None and len(labels) == n:
        lay = list(layout) if layout is not None and len(layout) == n else [None] * n
        return [str(x) for x in labels], [str(x) if x in POSITIONS else None for x in lay], "reader metadata"
    fmt = str(meta.get("format", ""))
    if n == 4:
        what = "PX4 log" if fmt.startswith("px4") else "simulator order" if not fmt else f"format {fmt}"
        return list(PX4_LABELS), list(SIM_LAYOUT), f"{what}: PX4 quad-x motors 1-4"
    return [f"motor{i + 1}" for i in range(n)], [None] * n, "column order (no layout known)"


def rotor_map(flight: Flight, vehicle: Any = None) -> RotorMap:
    """Simulator rotor index -> ``esc`` column and label (module docstring)."""
    labels, layout, source = log_labels(flight)
    n = len(labels)
    sim_pos = _sim_positions(vehicle) or list(SIM_LAYOUT)
    notes = []
    if n == 4 and all(p is not None for p in layout) and len(set(layout)) == 4:
        cols = [layout.index(p) for p in sim_pos]
        return RotorMap(cols, [labels[c] for c in cols], list(sim_pos), source, notes)
    if n:
        notes.append("rotor positions unknown: simulator rotor k taken as esc column k")
    cols = list(range(n))
    return RotorMap(cols, labels, [sim_pos[k] if k < len(sim_pos) else None for k in cols], source, notes)
