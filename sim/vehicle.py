"""Vehicle parameters and the simulator configuration.

:class:`VehicleParams` holds the rigid body (mass, inertia), the geometry of rotors, anemometers,
IMU and barometer (body FRD, metres, relative to the centre of mass, as in the paper and PX4), the
environment (air density, gravity) and the parameter dataclass of every dynamics effect. Its
defaults live in ``assets/quadrotor.toml`` with a source or stated assumption next to each value;
:func:`load_vehicle` reads them and applies nested overrides. Vehicle presets of the real-log
vehicles (``assets/vehicles/<name>.toml``: ``crazyflie``, ``dido``, ``neural-fly``,
``neuromhe``; :func:`vehicle_presets`) hold what differs from the paper's file, each value with
its source; ``load_vehicle("crazyflie")`` loads one, and the preset's name is kept in
``VehicleParams.preset``. A vehicle may carry no anemometers (empty positions and axes): the
presets of the real-log vehicles do, as the real vehicles, and their flights have no
``anemometer`` stream and no ``induced_flow`` truth field.

:class:`SimConfig` is what a flight was generated with: the on/off switch of every registered
effect (:mod:`sim.effects.registry`), the vehicle and the physics rate. ``to_metadata()`` is what
goes into ``flight.metadata``; :func:`config_from_metadata` rebuilds the configuration from it.

Geometry conventions: rotor ``i`` spins with ``rotor_spin[i] = +1`` counter-clockwise seen from
above (angular velocity along body -z FRD = +z FLU), ``-1`` clockwise; its thrust acts along body
-z FRD. Anemometer ``j`` reads the air velocity relative to the sensor along
``anemometer_axes_frd[j]`` (a unit vector; the columns of the paper's ``R_0``).
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import tomllib
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from flightlog.errors import FormatError, ValidationError

from .effects import registry
from .effects.battery import BatteryParams
from .effects.drag import ParasiticDragParams
from .effects.ground_effect import GroundEffectParams
from .effects.induced_flow import InducedFlowParams
from .effects.motor import MotorParams
from .effects.rotor import RotorParams
from .effects.wind import WindParams

__all__ = [
    "EFFECT_SECTIONS",
    "SimConfig",
    "VehicleParams",
    "config_from_metadata",
    "dynamics_effects",
    "load_vehicle",
    "vehicle_from_dict",
    "vehicle_presets",
    "vehicle_to_dict",
]

_T_FRD_FLU = np.diag([1.0, -1.0, -1.0])

#: VehicleParams field -> parameter dataclass of that effect section (a table of the toml)
EFFECT_SECTIONS: dict[str, type] = {
    "rotor": RotorParams,
    "motor": MotorParams,
    "battery": BatteryParams,
    "drag": ParasiticDragParams,
    "ground_effect": GroundEffectParams,
    "induced_flow": InducedFlowParams,
    "wind": WindParams,
}

Vec3 = tuple[float, float, float]


def _vec3(value: Any, where: str) -> Vec3:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValidationError(f"{where}: needs 3 finite numbers, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _vec3_rows(value: Any, where: str, n: int | None = None, allow_empty: bool = False) -> tuple[Vec3, ...]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValidationError(f"{where}: needs rows of 3 numbers, got {value!r}") from None
    if allow_empty and arr.size == 0 and (n is None or n == 0):
        return ()
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and arr.shape[0] != n) or arr.shape[0] == 0:
        want = f"({n}, 3)" if n is not None else "(k, 3)"
        raise ValidationError(f"{where}: needs shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValidationError(f"{where}: has non-finite values")
    return tuple((float(r[0]), float(r[1]), float(r[2])) for r in arr)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class VehicleParams:
    """Everything physical about the vehicle (SI units; geometry in body FRD about the CoM)."""

    mass: float  # kg
    inertia: Vec3  # kg m^2, principal moments about body x, y, z at the CoM (FRD = FLU diagonal)
    rotor_positions_frd: tuple[Vec3, ...]  # m, rotor hubs (4, 3), PX4 quad-x order
    rotor_spin: tuple[int, ...]  # +1 CCW seen from above, -1 CW (4,)
    anemometer_positions_frd: tuple[Vec3, ...]  # m, sensor centres delta_j (A, 3)
    anemometer_axes_frd: tuple[Vec3, ...]  # unit channel axes (A, 3) = columns of R_0
    imu_position_frd: Vec3  # m
    baro_position_frd: Vec3  # m
    gear_height: float  # m, height of the CoM above the floor when landed
    rho: float  # kg/m^3, air density (constant over a flight)
    gravity: float  # m/s^2
    rotor: RotorParams = field(default_factory=RotorParams)
    motor: MotorParams = field(default_factory=MotorParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    drag: ParasiticDragParams = field(default_factory=ParasiticDragParams)
    ground_effect: GroundEffectParams = field(default_factory=GroundEffectParams)
    induced_flow: InducedFlowParams = field(default_factory=InducedFlowParams)
    wind: WindParams = field(default_factory=WindParams)
    #: "custom" (the positions and axes as given) or a preset of ``sim.sensors.anemometer.MOUNTS``
    #: ("mast", "rotor_tip") that sets them
    anemometer_mount: str = "custom"
    #: the preset the parameters come from (``assets/vehicles/<preset>.toml``, "paper" for
    #: ``assets/quadrotor.toml``); overrides applied on top keep the name
    preset: str = "paper"
    #: parameters of the effects of the kernel's extension point (:mod:`sim.effects.extension`)
    #: and of the sensor-stream errors (:mod:`sim.sensors.stream_errors`, e.g. ``imu_scale_bias``):
    #: ``(name, params)`` pairs sorted by name (a mapping is accepted); an effect not listed uses
    #: its dataclass defaults (:meth:`extra_params`). A table ``[<effect name>]`` of a vehicle file
    extra_effects: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        w = "VehicleParams"
        self._check_extra_effects(w)
        for name in ("mass", "gear_height", "rho", "gravity"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)):
                raise ValidationError(f"{w}.{name}: must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("mass", "rho"):
            if getattr(self, name) <= 0:
                raise ValidationError(f"{w}.{name}: must be > 0, got {getattr(self, name)}")
        if self.gravity < 0 or self.gear_height < 0:
            raise ValidationError(f"{w}: gravity and gear_height must be >= 0")
        inertia = _vec3(self.inertia, f"{w}.inertia")
        a, b, c = inertia
        if min(inertia) <= 0 or a + b < c or b + c < a or a + c < b:
            raise ValidationError(
                f"{w}.inertia: principal moments must be > 0 and satisfy the triangle inequality, "
                f"got {inertia}"
            )
        object.__setattr__(self, "inertia", inertia)
        object.__setattr__(
            self, "rotor_positions_frd", _vec3_rows(self.rotor_positions_frd, f"{w}.rotor_positions_frd", 4)
        )
        spin = tuple(int(s) for s in np.asarray(self.rotor_spin).ravel())
        if len(spin) != 4 or any(s not in (-1, 1) for s in spin):
            raise ValidationError(f"{w}.rotor_spin: needs four values of +1 or -1, got {self.rotor_spin!r}")
        object.__setattr__(self, "rotor_spin", spin)
        from .mounts import MOUNTS

        if self.anemometer_mount != "custom":
            if self.anemometer_mount not in MOUNTS:
                raise ValidationError(
                    f"{w}.anemometer_mount: unknown mount {self.anemometer_mount!r} "
                    f"(known: custom, {', '.join(MOUNTS)})"
                )
            preset_pos, preset_axes = MOUNTS[self.anemometer_mount]
            given = (
                np.asarray(self.anemometer_positions_frd, dtype=float).shape,
                np.asarray(self.anemometer_axes_frd, dtype=float).shape,
            )
            if given != ((len(preset_pos), 3), (len(preset_axes), 3)) or not (
                np.allclose(self.anemometer_positions_frd, preset_pos, rtol=0.0, atol=1e-9)
                and np.allclose(self.anemometer_axes_frd, preset_axes, rtol=0.0, atol=1e-9)
            ):
                raise ValidationError(
                    f"{w}.anemometer_mount: the preset {self.anemometer_mount!r} sets the anemometer "
                    'positions and axes, which are given otherwise; set anemometer_mount = "custom" '
                    "to give your own"
                )
        # no rows: a vehicle without anemometers (the real-log presets; no ``anemometer`` stream)
        pos = _vec3_rows(self.anemometer_positions_frd, f"{w}.anemometer_positions_frd", allow_empty=True)
        axes = _vec3_rows(self.anemometer_axes_frd, f"{w}.anemometer_axes_frd", len(pos), allow_empty=True)
        norms = np.linalg.norm(np.asarray(axes).reshape(-1, 3), axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-6):
            raise ValidationError(
                f"{w}.anemometer_axes_frd: axes must be unit vectors, norms {norms.tolist()}"
            )
        object.__setattr__(self, "anemometer_positions_frd", pos)
        object.__setattr__(self, "anemometer_axes_frd", axes)
        object.__setattr__(self, "imu_position_frd", _vec3(self.imu_position_frd, f"{w}.imu_position_frd"))
        object.__setattr__(self, "baro_position_frd", _vec3(self.baro_position_frd, f"{w}.baro_position_frd"))
        for name, cls in EFFECT_SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ValidationError(
                    f"{w}.{name}: must be a {cls.__name__}, got {type(getattr(self, name)).__name__}"
                )

    def _check_extra_effects(self, w: str) -> None:
        from .effects import extension

        raw = self.extra_effects
        pairs = list(raw.items()) if isinstance(raw, Mapping) else [tuple(p) for p in raw]
        known = {**extension.extra_names(), **_stream_error_entries()}
        out = []
        for name, params in pairs:
            entry = known.get(name)
            if entry is None:
                raise ValidationError(
                    f"{w}.extra_effects: unknown effect '{name}' (known: {', '.join(sorted(known))})"
                )
            if isinstance(params, Mapping):
                params = _build_dataclass(entry.params_cls, params, f"{w} [{name}]")
            if not isinstance(params, entry.params_cls):
                raise ValidationError(
                    f"{w}.extra_effects: '{name}' needs a {entry.params_cls.__name__}, got {params!r}"
                )
            out.append((str(name), params))
        object.__setattr__(self, "extra_effects", tuple(sorted(out, key=lambda p: p[0])))

    def extra_params(self, name: str) -> Any:
        """The parameters of extension effect or sensor-stream error ``name``: the vehicle's,
        else its defaults."""
        for key, params in self.extra_effects:
            if key == name:
                return params
        from .effects import extension

        return {**extension.extra_names(), **_stream_error_entries()}[name].params_cls()

    # ------------------------------------------------------------------ derived arrays (read-only)
    @property
    def n_anemometers(self) -> int:
        return len(self.anemometer_positions_frd)

    @cached_property
    def inertia_matrix(self) -> np.ndarray:
        """(3, 3) inertia tensor about the CoM (diagonal; identical in FRD and FLU)."""
        return _readonly(np.diag(self.inertia))

    @cached_property
    def rotor_positions_flu(self) -> np.ndarray:
        """(4, 3) rotor hubs in body FLU (the simulator's frame)."""
        return _readonly(np.asarray(self.rotor_positions_frd) @ _T_FRD_FLU)

    @cached_property
    def spin_array(self) -> np.ndarray:
        """(4,) spin directions as floats (+1 CCW seen from above)."""
        return _readonly(np.asarray(self.rotor_spin, dtype=float))

    @cached_property
    def anemometer_positions_flu(self) -> np.ndarray:
        return _readonly(np.asarray(self.anemometer_positions_frd, dtype=float).reshape(-1, 3) @ _T_FRD_FLU)

    @cached_property
    def anemometer_axes_flu(self) -> np.ndarray:
        return _readonly(np.asarray(self.anemometer_axes_frd, dtype=float).reshape(-1, 3) @ _T_FRD_FLU)

    @cached_property
    def imu_position_flu(self) -> np.ndarray:
        return _readonly(np.asarray(self.imu_position_frd) @ _T_FRD_FLU)

    @cached_property
    def baro_position_flu(self) -> np.ndarray:
        return _readonly(np.asarray(self.baro_position_frd) @ _T_FRD_FLU)

    def replace(self, **changes: Any) -> VehicleParams:
        """A copy with fields replaced (effect sections may be given as dicts of their fields)."""
        d = vehicle_to_dict(self)
        _deep_merge(d, changes, "VehicleParams.replace")
        _apply_mount(d, changes)
        return vehicle_from_dict(d)


# ---------------------------------------------------------------------- construction from dicts
_VEHICLE_SCALARS = tuple(
    f.name
    for f in dataclasses.fields(VehicleParams)
    if f.name not in EFFECT_SECTIONS and f.name != "extra_effects"
)


def _stream_error_entries() -> dict[str, Any]:
    """The registered sensor-stream errors (:data:`sim.sensors.stream_errors.STREAM_ERRORS`)."""
    registry.import_effect_modules()
    # looked up by name, not imported: the vehicle needs only the errors' parameter classes, and
    # an import statement here would put every sensor module among the sources the compiled flight
    # loop's disk cache depends on (sim.jit.source_files follows import statements)
    return importlib.import_module("sim.sensors.stream_errors").STREAM_ERRORS


def _extra_sections() -> dict[str, type]:
    """Effect name -> parameter class of the kernel's extension effects and of the sensor-stream
    errors (tables named after them)."""
    from .effects import extension

    entries = {**extension.extra_names(), **_stream_error_entries()}
    return {name: e.params_cls for name, e in entries.items()}


#: vehicle fields that may be absent (their default applies)
_VEHICLE_OPTIONAL = ("anemometer_mount", "preset")


def _to_python(value: Any) -> Any:
    """Lists (from TOML or JSON) to tuples, recursively; numpy scalars to Python numbers."""
    if isinstance(value, (list, tuple)):
        return tuple(_to_python(v) for v in value)
    if isinstance(value, np.ndarray):
        return _to_python(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def _build_dataclass(cls: type, values: Mapping[str, Any], where: str) -> Any:
    """``cls(**values)`` with unknown keys reported, nested dataclass fields built from dicts."""
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValidationError(
            f"{where}: unknown parameter(s) {', '.join(unknown)} for {cls.__name__} "
            f"(known: {', '.join(known)})"
        )
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in values.items():
        hint = hints.get(key)
        if dataclasses.is_dataclass(hint) and isinstance(value, Mapping):
            kwargs[key] = _build_dataclass(hint, value, f"{where}.{key}")
        else:
            kwargs[key] = _to_python(value)
    try:
        return cls(**kwargs)
    except ValidationError as exc:
        raise ValidationError(f"{where}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{where}: invalid {cls.__name__} ({exc})") from None


def vehicle_to_dict(vehicle: VehicleParams) -> dict[str, Any]:
    """The vehicle as a JSON-friendly nested dict (the inverse of :func:`vehicle_from_dict`); the
    parameters of extension effects the vehicle sets are tables named after the effect."""
    d = registry.params_to_dict(vehicle)
    del d["extra_effects"]
    for name, params in vehicle.extra_effects:
        d[name] = registry.params_to_dict(params)
    return d


def vehicle_from_dict(d: Mapping[str, Any], where: str = "vehicle") -> VehicleParams:
    """A :class:`VehicleParams` from a nested dict (vehicle fields + one dict per effect section).

    Effect sections that are absent take their dataclass defaults; unknown keys raise
    :class:`~flightlog.errors.ValidationError` naming them.
    """
    extra = _extra_sections()
    known = set(_VEHICLE_SCALARS) | set(EFFECT_SECTIONS) | set(extra)
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValidationError(
            f"{where}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
        )
    missing = [k for k in _VEHICLE_SCALARS if k not in d and k not in _VEHICLE_OPTIONAL]
    if missing:
        raise ValidationError(f"{where}: missing vehicle parameter(s) {', '.join(missing)}")
    kwargs: dict[str, Any] = {k: _to_python(d[k]) for k in _VEHICLE_SCALARS if k in d}
    for name, cls in EFFECT_SECTIONS.items():
        section = d.get(name, {})
        if isinstance(section, cls):
            kwargs[name] = section
            continue
        if not isinstance(section, Mapping):
            raise ValidationError(
                f"{where}.{name}: must be a table of {cls.__name__} fields, got {section!r}"
            )
        kwargs[name] = _build_dataclass(cls, section, f"{where} [{name}]")
    pairs = []
    for name, cls in extra.items():
        if name in d:
            section = d[name]
            if not isinstance(section, (Mapping, cls)):
                raise ValidationError(
                    f"{where}.{name}: must be a table of {cls.__name__} fields, got {section!r}"
                )
            if not isinstance(section, cls):
                section = _build_dataclass(cls, section, f"{where} [{name}]")
            pairs.append((name, section))
    if pairs:
        kwargs["extra_effects"] = tuple(pairs)
    try:
        return VehicleParams(**kwargs)
    except ValidationError as exc:
        raise ValidationError(f"{where}: {exc}") from None


def _deep_merge(base: dict[str, Any], overrides: Mapping[str, Any], where: str) -> None:
    """Merge ``overrides`` into ``base`` in place; dict values merge into dict sections."""
    sections = {**EFFECT_SECTIONS, **_extra_sections()}
    for key, value in overrides.items():
        if key in sections:
            if not isinstance(value, Mapping):
                raise ValidationError(f"{where}: section '{key}' must be a dict of parameters, got {value!r}")
            section = base.setdefault(key, {})
            cls = sections[key]
            names = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(value) - names)
            if unknown:
                raise ValidationError(
                    f"{where}: unknown parameter(s) {', '.join(unknown)} in section '{key}' "
                    f"({cls.__name__} has: {', '.join(sorted(names))})"
                )
            section.update(value)
        elif key == "vehicle" and isinstance(value, Mapping):
            _deep_merge(base, value, where)
        elif key in _VEHICLE_SCALARS:
            base[key] = value
        else:
            known = sorted(set(_VEHICLE_SCALARS) | set(sections))
            raise ValidationError(f"{where}: unknown key '{key}' (known: {', '.join(known)})")


def _apply_mount(d: dict[str, Any], overrides: Mapping[str, Any]) -> None:
    """After merging ``overrides``: a mounting preset they choose sets the anemometer positions and
    axes; positions or axes they give without a preset make the mounting ``"custom"``."""
    from .mounts import MOUNTS

    flat = dict(overrides)
    if isinstance(flat.get("vehicle"), Mapping):
        flat.update(flat["vehicle"])
    geometry = {"anemometer_positions_frd", "anemometer_axes_frd"} & set(flat)
    if "anemometer_mount" in flat:
        mount = d.get("anemometer_mount")
        if mount in MOUNTS and not geometry:
            d["anemometer_positions_frd"], d["anemometer_axes_frd"] = MOUNTS[mount]
    elif geometry and d.get("anemometer_mount", "custom") != "custom":
        d["anemometer_mount"] = "custom"


#: the preset that is :file:`assets/quadrotor.toml` itself (the paper's vehicle, the default)
DEFAULT_PRESET = "paper"


def vehicle_presets() -> list[str]:
    """Names of the vehicle presets: ``"paper"`` and every ``assets/vehicles/<name>.toml``."""
    from assets import asset_path

    folder = asset_path("quadrotor.toml").parent / "vehicles"
    names = sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []
    return [DEFAULT_PRESET, *[n for n in names if n != DEFAULT_PRESET]]


def _is_preset_name(path: str | Path) -> bool:
    text = str(path)
    return isinstance(path, str) and "/" not in text and "\\" not in text and not text.endswith(".toml")


def _read_vehicle_toml(path: Path) -> dict[str, Any]:
    """A vehicle parameter file as the flat dict of :func:`vehicle_from_dict` (tables as dicts)."""
    try:
        with path.open("rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise FormatError(f"{path}: vehicle parameter file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(f"{path}: not valid TOML ({exc})") from None
    d: dict[str, Any] = {}
    for key, value in raw.items():
        if key == "vehicle":
            if not isinstance(value, Mapping):
                raise FormatError(f"{path}: [vehicle] must be a table")
            d.update(value)
        elif key in EFFECT_SECTIONS or key in _extra_sections():
            d[key] = dict(value)
        else:
            known = ["vehicle", *EFFECT_SECTIONS, *_extra_sections()]
            raise ValidationError(f"{path}: unknown table [{key}] (known: {', '.join(known)})")
    return d


def load_vehicle(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> VehicleParams:
    """Vehicle parameters from a preset name or a TOML file (default: the paper's vehicle,
    the packaged ``assets/quadrotor.toml``).

    ``path`` is a preset name (:func:`vehicle_presets`: ``"paper"``, ``"crazyflie"``, ``"dido"``,
    ``"neural-fly"``, ``"neuromhe"``) or a file. A file has a ``[vehicle]`` table (the rigid body,
    geometry and environment fields of :class:`VehicleParams`) and one table per effect section
    (``[rotor]``, ``[motor]``, ``[battery]``, ``[drag]``, ``[ground_effect]``, ``[induced_flow]``,
    ``[wind]``). A preset ``assets/vehicles/<name>.toml`` has the same tables and holds only what
    differs from the paper's file: each value it gives replaces the paper's, everything else is the
    paper's (its docstring and comments say which values are the paper's by default).
    ``overrides`` is a nested dict applied on top, e.g. ``{"mass": 0.55, "motor": {"tau_up": 0.03}}``.
    Unknown keys or preset names raise :class:`~flightlog.errors.ValidationError`; a missing or
    malformed file :class:`~flightlog.errors.FormatError`.
    """
    from assets import asset_path

    paper_path = asset_path("quadrotor.toml")
    preset: str | None = None
    if path is None:
        path = paper_path
        preset = DEFAULT_PRESET
    elif _is_preset_name(path):
        preset = str(path)
        if preset == DEFAULT_PRESET:
            path = paper_path
        else:
            path = paper_path.parent / "vehicles" / f"{preset}.toml"
            if not path.is_file():
                raise ValidationError(
                    f"unknown vehicle preset '{preset}' (known: {', '.join(vehicle_presets())})"
                )
    path = Path(path)
    d = _read_vehicle_toml(path)
    if preset is not None and preset != DEFAULT_PRESET:
        # a preset is the paper's file with the preset's values replacing the paper's
        own = d
        d = _read_vehicle_toml(paper_path)
        _deep_merge(d, copy.deepcopy(own), f"{path.name}")
        _apply_mount(d, own)
    if preset is not None:
        d["preset"] = preset
    if overrides:
        _deep_merge(d, copy.deepcopy(dict(overrides)), f"{path.name} overrides")
        _apply_mount(d, overrides)
    return vehicle_from_dict(d, where=path.name + (" with overrides" if overrides else ""))


# ---------------------------------------------------------------------- simulator configuration
def _ensure_effects_registered() -> None:
    """Import every dynamics effect module so that its registry entries exist, and every other
    module of ``sim.effects`` and ``sim.sensors`` (the sensor effects, effects added later)."""
    from .effects import (  # noqa: F401
        battery,
        drag,
        ground_effect,
        induced_flow,
        motor,
        rotor,
        wind,
    )

    registry.import_effect_modules()


def dynamics_effects() -> list[str]:
    """Names of the registered dynamics effects (group ``"dynamics"``), in registry order."""
    _ensure_effects_registered()
    return [n for n, info in registry.EFFECTS.items() if info.group == "dynamics"]


def _default_effects() -> dict[str, bool]:
    _ensure_effects_registered()
    return {name: info.default_on for name, info in registry.EFFECTS.items()}


def _default_vehicle() -> VehicleParams:
    return load_vehicle()


@dataclass
class SimConfig:
    """A simulator configuration: enabled effects, vehicle parameters, physics rate.

    ``effects`` maps every registered effect name to on/off (defaults: the registry's
    ``default_on``; entries registered later, e.g. by sensor modules imported afterwards, count as
    their default when absent). ``physics_rate_hz`` is the MuJoCo step rate.
    """

    effects: dict[str, bool] = field(default_factory=_default_effects)
    vehicle: VehicleParams = field(default_factory=_default_vehicle)
    physics_rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        _ensure_effects_registered()
        unknown = sorted(set(self.effects) - set(registry.EFFECTS))
        if unknown:
            raise ValidationError(
                f"SimConfig.effects: unknown effect(s) {', '.join(unknown)} "
                f"(known: {', '.join(registry.EFFECTS)})"
            )
        self.effects = {k: bool(v) for k, v in self.effects.items()}
        if not (np.isfinite(self.physics_rate_hz) and self.physics_rate_hz > 0):
            raise ValidationError(f"SimConfig.physics_rate_hz: must be > 0, got {self.physics_rate_hz!r}")
        self.physics_rate_hz = float(self.physics_rate_hz)

    @property
    def dt(self) -> float:
        """Physics step (s)."""
        return 1.0 / self.physics_rate_hz

    def on(self, name: str) -> bool:
        """Whether effect ``name`` is enabled (its registry default when not listed)."""
        if name in self.effects:
            return self.effects[name]
        info = registry.EFFECTS.get(name)
        if info is None:
            raise ValidationError(f"unknown effect '{name}' (known: {', '.join(registry.EFFECTS)})")
        return info.default_on

    def with_effects(self, **switches: bool) -> SimConfig:
        """A copy with some effects switched, e.g. ``cfg.with_effects(wind=True, ground_effect=False)``."""
        effects = dict(self.effects)
        for k, v in switches.items():
            if k not in registry.EFFECTS:
                raise ValidationError(f"unknown effect '{k}' (known: {', '.join(registry.EFFECTS)})")
            effects[k] = bool(v)
        return SimConfig(effects=effects, vehicle=self.vehicle, physics_rate_hz=self.physics_rate_hz)

    def effect_params(self, name: str) -> Any:
        """The parameter dataclass instance an effect uses (from the vehicle), or None."""
        info = registry.EFFECTS.get(name)
        if info is None or info.params_cls is None:
            return None
        from .effects import extension

        if name in extension.EXTRA_EFFECTS or name in _stream_error_entries():
            return self.vehicle.extra_params(name)
        for section in EFFECT_SECTIONS:
            value = getattr(self.vehicle, section)
            if isinstance(value, info.params_cls):
                return value
        return None

    def to_metadata(self) -> dict[str, Any]:
        """JSON-friendly description: every effect (on/off, group, parameter values), vehicle, rate."""
        _ensure_effects_registered()
        effects: dict[str, Any] = {}
        for name, info in registry.EFFECTS.items():
            params = self.effect_params(name)
            effects[name] = {
                "on": self.on(name),
                "group": info.group,
                "params_class": info.params_cls.__name__ if info.params_cls is not None else None,
                "params": registry.params_to_dict(params) if params is not None else None,
            }
        return {
            "physics_rate_hz": self.physics_rate_hz,
            "effects": effects,
            "vehicle": vehicle_to_dict(self.vehicle),
        }

    @classmethod
    def from_effects_spec(
        cls,
        spec: str,
        vehicle: VehicleParams | None = None,
        physics_rate_hz: float = 1000.0,
    ) -> SimConfig:
        """Parse ``"-ground_effect,+wind"``: start from the defaults, switch effects on (+) or off (-).

        A bare name switches it on; ``all`` / ``none`` (optionally with a ``:group`` suffix such as
        ``none:dynamics``) switch every effect (of that group) before the following tokens.
        Whitespace is ignored; an empty spec gives the defaults.
        """
        _ensure_effects_registered()
        effects = _default_effects()
        for raw in spec.split(","):
            token = raw.strip()
            if not token:
                continue
            word, _, group = token.partition(":")
            if word in ("all", "none"):
                names = [n for n, i in registry.EFFECTS.items() if not group or i.group == group]
                if group and not names:
                    groups = sorted({i.group for i in registry.EFFECTS.values()})
                    raise ValidationError(
                        f"effects spec {spec!r}: unknown group '{group}' (known: {', '.join(groups)})"
                    )
                for n in names:
                    effects[n] = word == "all"
                continue
            sign, name = (token[0], token[1:].strip()) if token[0] in "+-" else ("+", token)
            if name not in registry.EFFECTS:
                raise ValidationError(
                    f"effects spec {spec!r}: unknown effect '{name}' (known: {', '.join(registry.EFFECTS)})"
                )
            effects[name] = sign == "+"
        return cls(
            effects=effects,
            vehicle=vehicle if vehicle is not None else load_vehicle(),
            physics_rate_hz=physics_rate_hz,
        )


def config_from_metadata(meta: Mapping[str, Any]) -> SimConfig:
    """Rebuild a :class:`SimConfig` from ``SimConfig.to_metadata()`` (or a flight's metadata).

    A simulated flight's metadata holds these keys at its top level (``effects``, ``vehicle``,
    ``physics_rate_hz``), so ``config_from_metadata(flight.metadata)`` works directly.
    """
    try:
        effects_meta = meta["effects"]
        vehicle = vehicle_from_dict(meta["vehicle"], where="metadata vehicle")
        rate = float(meta["physics_rate_hz"])
    except KeyError as exc:
        raise ValidationError(f"simulator metadata: missing '{exc.args[0]}'") from None
    _ensure_effects_registered()
    effects = {}
    for name, entry in effects_meta.items():
        on = entry["on"] if isinstance(entry, Mapping) else entry
        if name in registry.EFFECTS:
            effects[name] = bool(on)
    return SimConfig(effects=effects, vehicle=vehicle, physics_rate_hz=rate)
