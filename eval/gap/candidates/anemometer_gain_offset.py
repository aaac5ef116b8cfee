r"""Candidate ``anemometer_gain_offset``: a gain and an offset of each anemometer channel.

The simulator's effect (:mod:`sim.sensors.anemometer_gain_offset`) maps channel ``j``'s reading
to ``u'_j = g_j u_j + o_j``; on the replay channel ``anemometer_flow_j``
(:mod:`eval.gap.channels_sensor`: the reading against the simulator's own flow model at the
anemometer sites evaluated along the log's mocap state and rotor speeds) the measured value
changes by

    delta_j = e_j u_nom,j + o_j,        g_j = 1 + e_j

with ``u_nom,j`` the channel's nominal prediction
(:func:`eval.gap.channels_sensor.nominal_anemometer_flow`, not the noisy reading: a regressor
with the channel's noise would bias the fitted gain). Linear in ``(e_j, o_j)``; the parameters
are the gain *errors* ``e_j`` so that the effect absent is ``theta = 0``.

Ranges: SFM3000 datasheet accuracy 1.5 % of the measured value, offset 0.1 slm (~0.005 m/s in
the 19.6 mm bore); a bent inlet, a partly blocked channel or another mount changes the effective
gain by several per cent (assumption): bounds ``e`` +-0.5, ``o`` +-1 m/s; selftest ranges as
:class:`sim.sensors.anemometer_gain_offset.AnemometerGainOffsetParams` documents them (gain
0.8 .. 1.2, offset up to 0.2 m/s), a channel reading low by 5-20 % and 0.05-0.2 m/s high. The
anemometer model's own per-unit gain error (1.5 %) and offset (0.005 m/s) are well below these.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from flightlog import Flight

from ..channels_sensor import (
    ANEMOMETER_CHANNELS,
    N_ANEMOMETER_CHANNELS,
    _anemometer_needs,
    nominal_anemometer_flow,
)
from .base import Candidate, ParamSpec, register_candidate

PARAMS = tuple(
    p
    for j in range(N_ANEMOMETER_CHANNELS)
    for p in (
        ParamSpec(f"gain_error_{j}", "1", -0.5, 0.5, (-0.2, -0.05)),
        ParamSpec(f"offset_{j}", "m/s", -1.0, 1.0, (0.05, 0.2)),
    )
)


def _needs(flight: Flight) -> str | None:
    return _anemometer_needs(N_ANEMOMETER_CHANNELS - 1)(flight)


def delta(flight: Flight, model, t: np.ndarray, theta: Mapping[str, float], rotor: int | None = None):
    u = nominal_anemometer_flow(flight, model, np.asarray(t, float))
    return {
        c: float(theta.get(f"gain_error_{j}", 0.0)) * u[:, j] + float(theta.get(f"offset_{j}", 0.0))
        for j, c in enumerate(ANEMOMETER_CHANNELS)
    }


def sim_config(theta: Mapping[str, float], rotor: int | None = None) -> dict:
    n = N_ANEMOMETER_CHANNELS
    return {
        "effects": "+anemometer_gain_offset",
        "vehicle": {
            "anemometer_gain_offset": {
                "gain": [1.0 + float(theta.get(f"gain_error_{j}", 0.0)) for j in range(n)],
                "offset": [float(theta.get(f"offset_{j}", 0.0)) for j in range(n)],
            }
        },
    }


CANDIDATE = register_candidate(
    Candidate(
        name="anemometer_gain_offset",
        params=PARAMS,
        channels=ANEMOMETER_CHANNELS,
        delta=delta,
        sim_config=sim_config,
        needs=_needs,
        linear=True,
        description="gain error and offset of each anemometer channel",
        tags=("sensor", "anemometer"),
    )
)
