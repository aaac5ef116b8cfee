r"""Replay channels of a trained network's estimate against the motion capture.

Registered in :data:`eval.gap.replay.CHANNELS` when :mod:`eval.gap` is imported (the import in its
``__init__``). A log that carries the ``network`` stream (``estimators.Estimator(models).predict``,
``aio predict``) of a network pretrained on simulated flights gets one channel per body axis:

* ``network_velocity_x/y/z`` (m/s, body FRD): ``network.velocity_body`` against the body velocity
  of the mocap, :math:`v^B = R^T v^N`, with :math:`v^N` the log's ``mocap.velocity`` where it has
  one, else the Savitzky-Golay derivative (quadratic, 0.1 s) of ``mocap.position``, and
  :math:`R` the mocap attitude (body FRD -> NED), both interpolated to the network's clock
  (:func:`eval.gap.channels_sensor.mocap_state`).

The residual is the network's velocity error. It is not a model of the vehicle: a phenomenon the
simulator the network was trained on leaves out (an anemometer effect such as the near-floor
ground flow, wind, a sensor error) shows in it where the phenomenon acts, which the localisation
(:mod:`eval.gap.localise`, by phase and regime) finds; the effect is then named on the physical
channels (e.g. ``anemometer_flow_*``), whose candidates' ``delta`` is the effect's physics.
No candidate acts on these channels: a network's response to an effect is not a closed formula.
"""

from __future__ import annotations

import numpy as np

from flightlog import Flight
from flightlog.frames import rotate_to_body

from .channels_sensor import _cached, _has_mocap_pose, _tkey, mocap_state
from .replay import Channel, _has, register_channel

__all__ = ["NETWORK_VELOCITY_CHANNELS", "mocap_body_velocity"]

NETWORK_VELOCITY_CHANNELS = ("network_velocity_x", "network_velocity_y", "network_velocity_z")


def _needs(flight: Flight) -> str | None:
    if not _has(flight, "network.velocity_body"):
        return "no network.velocity_body (run a velocity network on the log: aio predict)"
    if not _has_mocap_pose(flight):
        return "no mocap pose (mocap.position, mocap.q)"
    return None


def mocap_body_velocity(flight: Flight, t: np.ndarray) -> np.ndarray:
    """Body velocity (n, 3) FRD m/s of the mocap on ``t`` (module docstring); NaN outside the
    mocap's span."""

    def compute():
        st = mocap_state(flight, np.asarray(t, float))
        ok = np.all(np.isfinite(st["q"]), 1) & np.all(np.isfinite(st["velocity"]), 1)
        out = np.full((len(t), 3), np.nan)
        if ok.any():
            out[ok] = rotate_to_body(st["q"][ok], st["velocity"][ok])
        return out

    return _cached(flight, ("mocap_body_velocity", *_tkey(t)), compute)


def _channel(axis: int) -> Channel:
    def measured(flight: Flight):
        net = flight["network"]
        return net.t, np.asarray(net.fields["velocity_body"], float).reshape(len(net.t), 3)[:, axis]

    return Channel(
        NETWORK_VELOCITY_CHANNELS[axis],
        "m/s",
        measured,
        lambda flight, model, t: mocap_body_velocity(flight, t)[:, axis],
        _needs,
        needs_model=False,
        description="the network's body velocity against the mocap's",
    )


for _i in range(3):
    register_channel(_channel(_i))
