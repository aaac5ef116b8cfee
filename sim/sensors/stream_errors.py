"""Sensor errors applied to a produced stream: the extension point of the sensor suite.

A sensor error that maps a sensor's output samples to erroneous ones (a fixed scale factor and
bias, an offset and a lag, a gain per channel, a shifted time stamp) is one module and its
registration: it calls :func:`register_stream_error` with its name (``<sensor>_<error>``), the
sensor, a frozen parameter dataclass and ``make(params) -> transform``, where
``transform(t, fields) -> (t, fields)`` maps one chunk of the stream (its time stamps and field
arrays, in order) to the erroneous chunk and may keep state between chunks (a filter), so that
applying it chunk by chunk and to the whole stream at once give the same numbers. The effect is
off by default and switched like every sensor effect (``aio generate --effects +imu_scale_bias``,
:meth:`sim.sensors.suite.SensorSuiteParams.with_effect`); its parameters are
``SensorSuiteParams.errors`` (``(name, params)`` pairs; defaults when absent), set from a flight's
configuration like those of the kernel's extension effects: a table named after the error in the
vehicle (``VehicleParams.extra_effects``; ``--config`` ``[vehicle.imu_scale_bias]``
``accel_bias = [0.1, 0.0, 0.0]``), which :func:`sim.episode.configure_sensors` hands to the suite
(and the flight's metadata ``effects.<name>.params`` records).

The suite applies the enabled errors of a sensor, in name order, to that sensor's stream after its
model produced it (:func:`sim.sensors.suite.simulate_sensors` and
:class:`sim.sensors.suite.SensorSuiteModel`); the attitude estimate is computed from the erroneous
IMU stream, as a flight controller would. The sensor-side truth (biases of the models) does not
include them: the registry entry and its parameters in the metadata are their truth.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.effects.registry import register_effect

from .base import SENSOR_EFFECT_SWITCHES

__all__ = ["STREAM_ERRORS", "StreamTransform", "apply_to_stream", "register_stream_error"]

#: ``transform(t, fields) -> (t, fields)`` on one chunk (module docstring)
StreamTransform = Callable[[np.ndarray, dict[str, np.ndarray]], tuple[np.ndarray, dict[str, np.ndarray]]]


@dataclass(frozen=True)
class _Entry:
    name: str
    sensor: str
    params_cls: type
    make: Callable[[Any], StreamTransform]


#: error name -> its registration
STREAM_ERRORS: dict[str, _Entry] = {}


def register_stream_error(
    name: str, sensor: str, params_cls: type, make: Callable[[Any], StreamTransform], description: str
) -> None:
    """Register the sensor error ``name`` of stream ``sensor`` (module docstring)."""
    if not (dataclasses.is_dataclass(params_cls) and params_cls.__dataclass_params__.frozen):
        raise TypeError(f"{name}: the parameter class must be a frozen dataclass")
    register_effect(name, f"sensor:{sensor}", params_cls, description, default_on=False)
    SENSOR_EFFECT_SWITCHES[name] = (sensor, name)
    STREAM_ERRORS[name] = _Entry(name, sensor, params_cls, make)


def apply_to_stream(stream, transforms: list[StreamTransform]):
    """The stream with ``transforms`` applied to all its samples at once (same name and specs)."""
    from flightlog import Stream

    if not transforms:
        return stream
    t = np.asarray(stream.t)
    fields = {k: np.asarray(stream[k]) for k in stream.fields}
    for tr in transforms:
        t, fields = tr(t, fields)
    return Stream(stream.name, t, fields, stream.specs)
