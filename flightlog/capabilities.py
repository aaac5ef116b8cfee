"""Which parts of the pipeline a flight supports, and the inputs it lacks for the others.

A real log rarely carries every stream of the data model (no public log has the paper's
anemometers), so the pipeline runs the parts a log supports and says what it skipped. This module
is the one place that says what each part reads, as a registry (:data:`PARTS`): a new part, or a
new substitute for an input, is one entry. Nothing here imports the rest of the project; the
inputs listed are those of the paper's design (Sec. III-IV) as implemented by
``estimators.features.DEFINITIONS`` and ``observer.aio.observer_inputs``.

Each part has *slots*; a slot is filled by the first of its alternatives (``stream.field``) that the
flight has. The first alternative is the paper's input; later ones are substitutes that real logs
offer (rotor speed for the ESC command, the ground-truth attitude for the flight controller's), and
using one is reported. A slot is ``required`` (the part cannot run without it) or optional (it runs
with less: a note says what is lost). A part may also name its *reference* slots: what training or
evaluation against ground truth needs (``truth`` in simulation, ``mocap`` in a real log). A part
whose requirements name another part (``part:velocity network``) needs that part supported;
``any_of`` names optional slots of which at least one must be filled. ``conditions`` name entries
of :data:`CONDITIONS`: what a part needs of the flight's content, not only of its streams (the
IMU-only dead reckoning starts at zero velocity, so the log must start still); each is checked
once the part's required slots are filled, and a failed one is a ``lacks`` entry with its reason.

These rules are the ones ``aio run`` applies on a real log (:func:`eval.odometry.run_supported`):
the dead reckoning runs without a magnetometer (the heading follows the gyro alone, from the
reference's first attitude), from a still start only; the attitude filter needs a still start or
a reference attitude to start from. ``tests/test_capabilities.py`` runs both on every shared real
set and checks that they agree.

:func:`capabilities` returns one row per part::

    {"part", "kind", "supported", "uses": {slot: "stream.field"}, "substitutes": {slot: ...},
     "lacks": [slot: alternatives...], "lacks_optional": [...], "reference": {...} | None,
     "reference_lacks": [...], "note"}

:func:`format_capabilities` prints them as the table of ``aio info --capabilities``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .flight import Flight


@dataclass(frozen=True)
class Slot:
    """One input of a part: a label and the ``stream.field`` alternatives that fill it."""

    label: str
    alternatives: tuple[str, ...]
    required: bool = True
    lost: str = ""  # what the part loses when an optional slot is empty


@dataclass(frozen=True)
class Part:
    """One part of the pipeline and what it reads."""

    name: str
    kind: str  # "filter", "network", "observer", "gap"
    slots: tuple[Slot, ...]
    reference: tuple[Slot, ...] = ()
    note: str = ""
    #: labels of optional slots of which at least one must be filled
    any_of: tuple[str, ...] = ()
    #: names of :data:`CONDITIONS` the flight's content must meet
    conditions: tuple[str, ...] = ()


#: Seconds at the start of a log over which a still start is judged: the observer's
#: ``ObserverConfig.init_s`` (its initial state is the mean of these samples).
STILL_INIT_S = 0.5
#: Standard gravity (m/s^2), the observer's ``ObserverConfig.gravity``.
STILL_GRAVITY = 9.80665
#: A still start: over the first :data:`STILL_INIT_S` s the mean specific force is within this of
#: gravity (m/s^2) ...
STILL_ACCEL_TOL = 0.5
#: ... the mean angular rate below this (rad/s) ...
STILL_GYRO_TOL = 0.1
#: ... and the reference's speed (``truth``, else ``mocap``, where it has a position) below this
#: (m/s) throughout: on the floor, or hovering in place (DIDO's circle sequences start hovering at
#: under 0.04 m/s; its other sequences start at 0.3 m/s and more).
STILL_SPEED_TOL = 0.1


def _reference(flight: Flight):
    for name in ("truth", "mocap"):
        if name in flight and "position" in flight[name]:
            return flight[name]
    return None


def starts_still(flight: Flight, init_s: float = STILL_INIT_S, gravity: float = STILL_GRAVITY) -> bool:
    """Whether the log starts still (:data:`STILL_ACCEL_TOL`, :data:`STILL_GYRO_TOL`,
    :data:`STILL_SPEED_TOL`), so that an observer may start at zero velocity; False without an IMU."""
    if not (has(flight, "imu.accel") and has(flight, "imu.gyro")):
        return False
    imu = flight["imu"]
    sel = imu.t <= imu.t[0] + init_s
    a_mean = np.asarray(imu["accel"], np.float64)[sel].mean(axis=0)
    w_mean = np.asarray(imu["gyro"], np.float64)[sel].mean(axis=0)
    if abs(float(np.linalg.norm(a_mean)) - gravity) >= STILL_ACCEL_TOL:
        return False
    if float(np.linalg.norm(w_mean)) >= STILL_GYRO_TOL:
        return False
    ref = _reference(flight)
    if ref is None:
        return True
    v = ref["velocity"] if "velocity" in ref else np.gradient(ref["position"], ref.t, axis=0)
    early = ref.t <= ref.t[0] + init_s
    return bool(np.all(np.linalg.norm(np.asarray(v, np.float64)[early], axis=1) < STILL_SPEED_TOL))


def _still_start(flight: Flight) -> str:
    if "truth" in flight or starts_still(flight):
        return ""
    return "the log starts moving; the observer starts at zero velocity"


def _initial_attitude(flight: Flight) -> str:
    if (
        "truth" in flight
        or starts_still(flight)
        or any(has(flight, a) for a in ("truth.q", "mocap.q", "attitude.q"))
    ):
        return ""
    return "the log starts in flight and has no reference attitude to start from"


#: Conditions on a real log's content: name -> (what it asks, check returning "" or why it fails).
#: A simulated flight (with ``truth``) meets them all: the simulator starts every flight on the
#: floor, and ``aio run`` runs every part on it (:func:`eval.odometry.run_odometry`).
CONDITIONS: dict[str, tuple[str, Callable[[Flight], str]]] = {
    "still start": ("starts still (on the floor or hovering in place)", _still_start),
    "initial attitude": ("starts still, or has a reference attitude to start from", _initial_attitude),
}


_IMU_ACCEL = Slot("accelerometer", ("imu.accel",))
_IMU_GYRO = Slot("gyro", ("imu.gyro",))
_ATT_REF = Slot("ground-truth attitude", ("truth.q", "mocap.q", "attitude.q"))
_VEL_REF = Slot("ground-truth velocity", ("truth.velocity", "mocap.velocity"))
_ACC_REF = Slot("ground-truth acceleration", ("truth.acceleration", "mocap.acceleration", "mocap.velocity"))
_POS_REF = Slot("ground-truth position", ("truth.position", "mocap.position"))
_MOTORS = Slot("motors", ("esc.command", "esc.rpm", "esc.pwm"))

#: What a reference alternative is, when it is not ground truth: by ``stream.field``, or by
#: ``(slot label, stream.field)`` where it depends on what the slot is for.
REFERENCE_NOTES: dict[str | tuple[str, str], str] = {
    "attitude.q": "the flight controller's estimate, not ground truth",
    "mocap.velocity": "differentiated",
    ("on-ground labels", "mocap.position"): "labels from motors and height",
    ("on-ground labels", "land_detected.landed"): "the flight controller's land detector",
    ("on-ground labels", "esc.command"): "labels from the motors alone",
}


def _reference_note(label: str, got: str) -> str:
    note = REFERENCE_NOTES.get((label, got), REFERENCE_NOTES.get(got, ""))
    return f" ({note})" if note else ""


#: The pipeline's parts (order = order of the table).
PARTS: tuple[Part, ...] = (
    Part(
        "attitude filter",
        "filter",
        (
            _IMU_ACCEL,
            _IMU_GYRO,
            Slot("magnetometer", ("mag.field",), False, "heading not observed (yaw drifts with the gyro)"),
        ),
        (_ATT_REF,),
        "Mahony filter with gyro bias (observer.attitude); compared with attitude.q where the log has one",
        conditions=("initial attitude",),
    ),
    Part(
        "pressure altitude",
        "filter",
        (
            Slot("barometer", ("baro.pressure",)),
            Slot("baro temperature", ("baro.temperature",), False, "standard temperature assumed"),
        ),
        (_POS_REF,),
        "flightlog.pressure_altitude",
    ),
    Part(
        "velocity network",
        "network",
        (Slot("anemometers", ("anemometer.flow",)), _IMU_GYRO),
        (_VEL_REF, _ATT_REF),
        "air velocity in the body frame (paper Sec. III-B)",
    ),
    Part(
        "acceleration network",
        "network",
        (
            _MOTORS,
            Slot("attitude", ("attitude.q", "mocap.q", "truth.q")),
            Slot(
                "battery voltage",
                ("battery.voltage",),
                False,
                "voltage sag not seen (fine with rotor speed, which already reflects it)",
            ),
            Slot("battery current", ("battery.current",), False, "current not seen"),
            Slot("anemometers", ("anemometer.flow",), False, "no airflow input (drag from wind unseen)"),
        ),
        (_ACC_REF,),
        "kinematic acceleration in NED (paper Sec. III-C)",
    ),
    Part(
        "status network",
        "network",
        (
            Slot("motors", _MOTORS.alternatives, False, "no motor input"),
            Slot("accelerometer", ("imu.accel",), False, "no specific-force input"),
            Slot("gyro", ("imu.gyro",), False, "no angular-rate input"),
            Slot("barometer", ("baro.pressure",), False, "no altitude change input"),
            Slot("battery voltage", ("battery.voltage",), False, "voltage not seen"),
            Slot("anemometers", ("anemometer.flow",), False, "no downwash input"),
        ),
        (
            Slot(
                "on-ground labels",
                ("truth.on_ground", "land_detected.landed", "mocap.position", "esc.command"),
            ),
        ),
        "on-ground probability (paper Sec. III-D); real labels from motors and height",
        any_of=("motors", "accelerometer"),
    ),
    Part(
        "observer",
        "observer",
        (
            _IMU_ACCEL,
            _IMU_GYRO,
            Slot("magnetometer", ("mag.field",)),
            Slot("barometer", ("baro.pressure",)),
            Slot("velocity network", ("part:velocity network",)),
            Slot("acceleration network", ("part:acceleration network",)),
            Slot("status network", ("part:status network",)),
        ),
        (_POS_REF, _VEL_REF),
        "AIO observer with the three networks (paper Sec. IV-C)",
    ),
    Part(
        "observer without barometer",
        "observer",
        (
            _IMU_ACCEL,
            _IMU_GYRO,
            Slot("magnetometer", ("mag.field",)),
            Slot("velocity network", ("part:velocity network",)),
            Slot("acceleration network", ("part:acceleration network",)),
            Slot("status network", ("part:status network",)),
        ),
        (_POS_REF, _VEL_REF),
        "ObserverConfig(use_baro=False)",
    ),
    Part(
        "observer, truth-derived network",
        "observer",
        (
            _IMU_ACCEL,
            _IMU_GYRO,
            Slot("magnetometer", ("mag.field",)),
            Slot("truth", ("truth.velocity",)),
            Slot("truth acceleration", ("truth.acceleration",)),
            Slot("truth status", ("truth.on_ground",)),
        ),
        (_POS_REF,),
        "observer.inputs.truth_network: simulated flights only",
    ),
    Part(
        "dead reckoning",
        "observer",
        (
            _IMU_ACCEL,
            _IMU_GYRO,
            Slot(
                "magnetometer",
                ("mag.field",),
                False,
                "heading follows the gyro alone, from the reference's first attitude (else north)",
            ),
        ),
        (_POS_REF,),
        "ObserverConfig(dead_reckoning=True): IMU only, the baseline (aio run: estimate_imu)",
        conditions=("still start",),
    ),
    Part("gap: specific force", "gap", (_IMU_ACCEL,), note="IMU noise, bias, vibration"),
    Part("gap: angular rate", "gap", (_IMU_GYRO,), note="gyro noise and bias"),
    Part("gap: magnetometer", "gap", (Slot("magnetometer", ("mag.field",)),), note="interference"),
    Part(
        "gap: barometer", "gap", (Slot("barometer", ("baro.pressure",)),), note="noise, drift, ground effect"
    ),
    Part("gap: anemometers", "gap", (Slot("anemometers", ("anemometer.flow",)),), note="induced flow"),
    Part(
        "gap: motors -> acceleration",
        "gap",
        (_MOTORS, Slot("attitude", ("attitude.q", "mocap.q", "truth.q"))),
        (_ACC_REF,),
        "rotor thrust, drag, wind: the dynamics residual",
    ),
    Part(
        "gap: battery",
        "gap",
        (Slot("battery voltage", ("battery.voltage",)), _MOTORS),
        note="battery sag against load",
    ),
)


def has(flight: Flight, need: str) -> bool:
    """Whether the flight has ``stream.field`` (or the stream, for a bare name)."""
    name, _, fld = need.partition(".")
    return name in flight.streams and (not fld or fld in flight.streams[name].fields)


def _fill(flight: Flight, slot: Slot, supported: Mapping[str, bool]) -> str | None:
    for alt in slot.alternatives:
        if alt.startswith("part:"):
            if supported.get(alt[5:], False):
                return alt
        elif has(flight, alt):
            return alt
    return None


def capabilities(flight: Flight, parts: Sequence[Part] = PARTS) -> list[dict[str, Any]]:
    """One row per part (see the module docstring), in the order of ``parts``."""
    rows: list[dict[str, Any]] = []
    supported: dict[str, bool] = {}
    for part in parts:
        uses: dict[str, str] = {}
        subs: dict[str, str] = {}
        lacks: list[str] = []
        lacks_opt: list[str] = []
        for slot in part.slots:
            got = _fill(flight, slot, supported)
            if got is None:
                if all(a.startswith("part:") for a in slot.alternatives):
                    text = "the " + " or ".join(a[5:] for a in slot.alternatives)
                else:
                    text = f"{slot.label} ({' | '.join(slot.alternatives)})"
                (lacks if slot.required else lacks_opt).append(
                    text + (f": {slot.lost}" if slot.lost and not slot.required else "")
                )
                continue
            uses[slot.label] = got.replace("part:", "")
            if got != slot.alternatives[0]:
                subs[slot.label] = f"{got} instead of {slot.alternatives[0]}"
        if part.any_of and not any(label in uses for label in part.any_of):
            lacks.append("one of " + " or ".join(part.any_of))
        if not lacks:
            for cond in part.conditions:
                asks, check = CONDITIONS[cond]
                why = check(flight)
                if why:
                    lacks.append(f"{asks}: {why}")
        ref: dict[str, str] | None = None
        ref_lacks: list[str] = []
        if part.reference:
            ref = {}
            for slot in part.reference:
                got = _fill(flight, slot, supported)
                if got is None:
                    ref_lacks.append(f"{slot.label} ({' | '.join(slot.alternatives)})")
                else:
                    ref[slot.label] = got + _reference_note(slot.label, got)
        ok = not lacks
        supported[part.name] = ok
        rows.append(
            {
                "part": part.name,
                "kind": part.kind,
                "supported": ok,
                "uses": uses,
                "substitutes": subs,
                "lacks": lacks,
                "lacks_optional": lacks_opt,
                "reference": ref,
                "reference_lacks": ref_lacks,
                "note": part.note,
            }
        )
    return rows


def format_capabilities(rows: Sequence[Mapping[str, Any]], source: str = "") -> str:
    """The human-readable table of ``aio info --capabilities``."""
    lines = [f"{source}  (pipeline parts this flight supports)" if source else "pipeline parts"]
    width = max(len(r["part"]) for r in rows) + 2
    for r in rows:
        status = "yes" if r["supported"] else "no"
        if r["supported"] and r["substitutes"]:
            status = "yes*"
        line = f"  {r['part']:<{width}} {status:<5}"
        if r["supported"]:
            line += " uses " + ", ".join(r["uses"].values())
        else:
            line += " lacks " + "; ".join(r["lacks"])
        lines.append(line)
        if r["supported"]:
            for s in r["substitutes"].values():
                lines.append(f"  {'':<{width}}       * {s}")
            for s in r["lacks_optional"]:
                lines.append(f"  {'':<{width}}       without {s}")
        if r["reference"] is not None and r["supported"]:
            if r["reference_lacks"]:
                lines.append(
                    f"  {'':<{width}}       no reference to evaluate: {'; '.join(r['reference_lacks'])}"
                )
            else:
                lines.append(f"  {'':<{width}}       evaluated against {', '.join(r['reference'].values())}")
    n = sum(r["supported"] for r in rows)
    lines.append(f"{n} of {len(rows)} parts supported")
    return "\n".join(lines)
