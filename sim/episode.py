"""What the environment (:mod:`sim.env`) and the scripted flights (:mod:`sim.flight`) share.

Both build an episode from the same pieces, and both import them from here (so neither imports
the other's module for them):

* :func:`sub_seeds` -- the simulator, sensor and estimator seeds an episode draws from its
  generator, so a flight of a batch gets the numbers of the same flight flown alone;
* :func:`setpoint_table` -- a pilot's setpoints as the rows the compiled loop follows;
* :func:`configure_sensors` -- the sensor effects of a simulator configuration
  (``aio generate --effects -imu_vibration``) applied to the sensor parameters, and the two made
  to agree, so that the flight's metadata says what the streams contain;
* :func:`flight_from_truth` / :func:`with_sensor_truth` -- the flight put together from its truth.
"""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np

from flightlog import FieldSpec, Flight, Stream
from flightlog.errors import ValidationError

from .control.px4 import FlightMode
from .effects import registry
from .estimates import EstimatorParams
from .sensors import SENSOR_EFFECT_SWITCHES, SENSOR_TRUTH_FIELDS, SensorSuiteParams, simulate_sensors
from .sensors.anemometer import anemometer_params_for_vehicle
from .vehicle import SimConfig

__all__ = ["configure_sensors", "flight_from_truth", "setpoint_table", "sub_seeds", "with_sensor_truth"]


def sub_seeds(rng: np.random.Generator) -> tuple[int, int, int]:
    """The simulator, sensor and estimator seeds an episode draws from its random generator."""
    s_sim, s_sens, s_est = (int(x) for x in rng.integers(0, 2**31 - 1, size=3))
    return s_sim, s_sens, s_est


def setpoint_table(setpoints) -> np.ndarray:
    """Rows (n, 11) of :class:`sim.pilots.Setpoints`: position (3), velocity (3), acceleration (3)
    NED, yaw, yaw rate (for :meth:`sim.env.QuadrotorEnv.set_setpoint_table`)."""
    return np.column_stack(
        [setpoints.position, setpoints.velocity, setpoints.acceleration, setpoints.yaw, setpoints.yaw_rate]
    )


def configure_sensors(
    config: SimConfig, sensors: SensorSuiteParams | None
) -> tuple[SimConfig, SensorSuiteParams]:
    """The configuration and sensor parameters a flight uses, with every sensor effect switched
    the same way in both.

    A sensor effect (``imu_vibration``, ...) can be switched in two places: the configuration
    (``SimConfig.effects``, from ``--effects`` or ``--config``) and the boolean field of the
    sensor's parameter dataclass. Each has the registry's default unless someone changed it, so
    a switch away from its default, in either place, wins; the returned configuration lists every
    sensor effect as the streams will have it (its metadata is the flight's ``effects``).
    """
    sensors = sensors if sensors is not None else SensorSuiteParams()
    if config.vehicle.n_anemometers == 0 and "anemometer" in sensors.streams:
        # a vehicle without anemometers (the real-log presets, assets/vehicles/): no such stream
        sensors = replace(sensors, streams=tuple(s for s in sensors.streams if s != "anemometer"))
    elif config.vehicle.n_anemometers > 0:
        # the sensor model at the sites the dynamics computes the flow at (anemometer_mount)
        anemometer = anemometer_params_for_vehicle(config.vehicle, sensors.anemometer)
        sensors = replace(sensors, anemometer=anemometer)
    current = sensors.effects()
    switches: dict[str, bool] = {}
    for name in SENSOR_EFFECT_SWITCHES:
        default = registry.EFFECTS[name].default_on
        in_config = config.on(name)
        on = in_config if in_config != default else current[name]
        if on != current[name]:
            sensors = sensors.with_effect(name, on)
        switches[name] = on
    if any(config.effects.get(name) != on for name, on in switches.items()):
        config = config.with_effects(**switches)
    return _agree_error_params(config, sensors)


def _agree_error_params(config: SimConfig, sensors: SensorSuiteParams) -> tuple[SimConfig, SensorSuiteParams]:
    """The parameters of the sensor-stream errors (:mod:`sim.sensors.stream_errors`) made the same
    in the vehicle (its ``[<error name>]`` tables: ``--config [vehicle.imu_scale_bias]``) and in
    the sensor parameters (``SensorSuiteParams.errors``): a table of the vehicle sets the suite's
    parameters, parameters given only to the suite are written into the vehicle (so the flight's
    metadata ``effects.<name>.params`` are the ones used); both given and different raises a
    :class:`ValidationError`. With neither (the default) nothing changes."""
    from .sensors.stream_errors import STREAM_ERRORS

    in_vehicle = {n: p for n, p in config.vehicle.extra_effects if n in STREAM_ERRORS}
    in_suite = dict(sensors.errors)
    if not in_vehicle and not in_suite:
        return config, sensors
    for name in sorted(set(in_vehicle) & set(in_suite)):
        if in_vehicle[name] != in_suite[name]:
            raise ValidationError(
                f"sensor error '{name}': parameters given both in the vehicle ([vehicle.{name}]: "
                f"{in_vehicle[name]}) and in the sensor parameters ({in_suite[name]}), and they differ"
            )
    merged = {**in_suite, **in_vehicle}
    n_anem = config.vehicle.n_anemometers
    prm = merged.get("anemometer_gain_offset")
    if prm is not None:
        for key in ("gain", "offset"):
            n = len(np.atleast_1d(getattr(prm, key)))
            if n not in (1, n_anem):
                raise ValidationError(
                    f"[vehicle.anemometer_gain_offset] {key}: {n} values for the vehicle's "
                    f"{n_anem} anemometer channels (give 1 or {n_anem})"
                )
    if set(in_suite) - set(in_vehicle):
        extra = dict(config.vehicle.extra_effects)
        extra.update({n: p for n, p in in_suite.items() if n not in in_vehicle})
        config = SimConfig(
            effects=dict(config.effects),
            vehicle=replace(config.vehicle, extra_effects=tuple(extra.items())),
            physics_rate_hz=config.physics_rate_hz,
        )
    if merged != in_suite:
        sensors = replace(sensors, errors=tuple(sorted(merged.items())))
    return config, sensors


def flight_from_truth(
    truth: Stream,
    sim_metadata: dict,
    sensor_params: SensorSuiteParams,
    sensor_seed: int,
    modes: np.ndarray | None,
    estimator: EstimatorParams,
    action_mode: str,
    streams=None,
) -> Flight:
    """A flight from its truth: every sensor stream (``streams``, else produced in bulk now from
    ``sensor_seed``: the bulk and streaming sensor models give the same numbers), the sensors'
    own truth (biases, noise levels: :data:`sim.sensors.SENSOR_TRUTH_FIELDS`) added to the truth
    stream as DESIGN.md's data model has it, the controller's ``fc_mode`` and ``land_detected``
    streams from ``modes`` (one per physics step), and metadata."""
    if streams is None:
        streams = simulate_sensors(Flight([truth], sim_metadata), sensor_params, seed=sensor_seed)
    truth = with_sensor_truth(truth, streams.sensor_truth)
    extra = []
    if modes is not None and modes.size:
        modes = np.asarray(modes, dtype=np.int32)
        landed = np.isin(modes, [int(FlightMode.DISARMED), int(FlightMode.IDLE), int(FlightMode.LANDED)])
        t = truth.t[: modes.size]
        extra = [
            Stream("fc_mode", t, {"mode": modes}, {"mode": FieldSpec("label", "", "hold")}),
            Stream("land_detected", t, {"landed": landed}, {"landed": "bool"}),
        ]
    meta = dict(sim_metadata)
    meta.update(
        {
            "sensors": streams.metadata,
            "estimator": asdict(estimator),
            "action_mode": action_mode,
            "fc_modes": {m.name: int(m) for m in FlightMode},
        }
    )
    return Flight([truth, *streams.values(), *extra], meta)


def with_sensor_truth(truth: Stream, sensor_truth: dict) -> Stream:
    """``truth`` with the fields of ``sensor_truth`` (on the same clock, ``t`` included) added."""
    extra = {k: v for k, v in sensor_truth.items() if k != "t"}
    if not extra:
        return truth
    t = sensor_truth["t"]
    if not np.array_equal(t, truth.t):
        raise ValidationError(
            f"sensor truth: on {t.size} instants, the truth stream on {truth.t.size}: not the same clock"
        )
    return truth.with_fields(extra, {k: SENSOR_TRUTH_FIELDS[k][0] for k in extra})
