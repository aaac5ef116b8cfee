"""Sim-to-real gap diagnosis (issue 17): a library; ``aio gap`` (:mod:`eval.cli_gap`) is a thin
command over it.

* :mod:`eval.gap.phases` -- flight phases (floor, takeoff, hover, cruise, landing) and regimes
  from a flight's own streams;
* :mod:`eval.gap.replay` -- the nominal model evaluated along a recorded flight: channels
  (measured, predicted, residual), the calibration of the nominal model (thrust coefficient,
  drag, motor shares, accelerometer bias at rest), the distribution comparison where nothing can
  be replayed; more channels in :mod:`eval.gap.channels_rot`, :mod:`eval.gap.channels_sensor`,
  :mod:`eval.gap.channels_network`;
* :mod:`eval.gap.localise` -- residual statistics per channel x phase x regime x band, scored
  against the reference flights' noise, ranked cells, departure spans (CUSUM), a heat map;
* :mod:`eval.gap.candidates` -- the candidate effects: parameters and replay signatures (one
  module each);
* :mod:`eval.gap.attribute` -- fit on the fit split, held-out score, forward selection,
  bootstrap, confounders, subtract / shrink;
* :mod:`eval.gap.diagnose` and :mod:`eval.gap.report` -- the pipeline of ``aio gap`` and its
  report; :mod:`eval.gap.rotors` -- simulator rotor index <-> the log's motor labels;
* :mod:`eval.gap.selftest` -- ``aio gap selftest``: withheld effects on simulated flights.
"""

# the channel modules beyond eval.gap.replay's own register themselves on import: importing any
# part of eval.gap makes every channel available (replay() evaluates all registered ones):
# channels_rot (moment_x/y/z, rotor_line[_yaw]_m1..4, trim_roll/pitch/yaw), channels_sensor
# (gyro_kinematic_*, baro_height, anemometer_flow_*), channels_network (network_velocity_x/y/z)
from . import channels_network, channels_rot, channels_sensor  # noqa: E402,F401
