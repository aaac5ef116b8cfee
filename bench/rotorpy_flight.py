"""Baseline for bench_sim_speed.py: a RotorPy flight, timed, run inside RotorPy's own environment.

Usage (by bench_sim_speed.py, with the interpreter of a virtual environment that has ``rotorpy``):
``python rotorpy_flight.py DURATION_S RATE_HZ`` prints one JSON line with the wall time.
RotorPy's Hummingbird vehicle, SE3 controller and a circular trajectory (as in its examples).
"""

import json
import sys
import time

import numpy as np
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.environments import Environment
from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
from rotorpy.vehicles.hummingbird_params import quad_params
from rotorpy.vehicles.multirotor import Multirotor

duration, rate = float(sys.argv[1]), float(sys.argv[2])
env = Environment(
    vehicle=Multirotor(quad_params),
    controller=SE3Control(quad_params),
    trajectory=ThreeDCircularTraj(radius=np.array([1.5, 1.5, 0.0]), freq=np.array([0.2, 0.2, 0.0])),
    sim_rate=rate,
)
x0 = {
    "x": np.array([1.5, 0.0, 0.0]),
    "v": np.zeros(3),
    "q": np.array([0, 0, 0, 1]),
    "w": np.zeros(3),
    "wind": np.zeros(3),
    "rotor_speeds": np.full(4, 1788.53),
}
env.vehicle.initial_state = x0
t0 = time.perf_counter()
result = env.run(t_final=duration, use_mocap=False, terminate=False, plot=False)
wall = time.perf_counter() - t0
print(
    json.dumps({"duration_s": duration, "rate_hz": rate, "wall_s": wall, "samples": int(len(result["time"]))})
)
