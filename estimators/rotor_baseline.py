"""Baselines for networks whose definitions read a motor substitute (``esc.rpm``, ``esc.pwm``).

The baselines of :mod:`estimators.baselines` read the ESC command (``esc.command``,
``esc.command_mean``). A real log often gives the rotor speed instead (DIDO's tachometers), for
which the physics is simpler and better known:

* Acceleration, :class:`RotorSpeedThrustBaseline`: Newton's equation of the paper's acceleration
  model (Sec. III-C) without the learned terms, ``A = g e3 - R e3 k sum_i omega_i^2``, with the
  rotor speeds ``omega_i`` (rad/s, from ``esc.rpm`` times ``2 pi / 60``), the attitude ``R`` from
  the definition's ``attitude.R`` channel and the one coefficient ``k = k_T / m`` (m/s^2 per
  (rad/s)^2, the specific thrust per rotor) fitted by least squares on the train split's samples
  in the air: thrust from rotor speed squared, the static thrust model of momentum/blade-element
  theory (``T = C_T rho n^2 D^4``). The mass is not needed (it is absorbed in ``k``); where the
  metadata has ``vehicle.mass`` the fitted ``k_T = k m`` is reported beside it. DIDO's own model
  has the same form (``a_z = kf sum (rpm / 1e4)^2``, the preset ``assets/vehicles/dido.toml``
  quotes kf = 1.025e-6 (m/s^2)/(rad/s)^2), so the fitted ``k`` is a check of units and frames.
  With ``esc.pwm`` the same model is fitted with the PWM in place of the rotor speed (thrust
  taken proportional to the square of the command, no battery term).
* Status, :class:`MotorThresholdBaseline`: on the ground below a threshold on the mean motor
  channel (``esc.rpm_mean`` or ``esc.pwm_mean``), chosen to maximise the train-split accuracy, as
  :class:`estimators.baselines.CommandThresholdBaseline` does with the command.

Both read their inputs by channel name from the raw (not standardised) feature arrays.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .baselines import CommandThresholdBaseline, _columns
from .features import FeatureError

#: rpm -> rad/s
RPM_TO_RAD_S = 2.0 * np.pi / 60.0


def motor_channel(defn: Mapping[str, Any]) -> str | None:
    """``"rpm"`` or ``"pwm"`` when the definition reads that substitute, else None."""
    for ch in defn["inputs"]:
        if ch.get("stream") == "esc" and ch.get("field") in ("rpm", "pwm"):
            return str(ch["field"])
    return None


class RotorSpeedThrustBaseline:
    """``A = g e3 - R e3 k sum_i omega_i^2`` with ``k`` fitted in the air (module docstring)."""

    def __init__(self, defn: Mapping[str, Any]):
        self.field = motor_channel(defn)
        if self.field is None:
            raise FeatureError(f"definition '{defn['name']}' reads no esc.rpm or esc.pwm channel")
        self.motors = _columns(defn, f"esc.{self.field}")
        self.rot = _columns(defn, "attitude.R", 9)
        self.scale = RPM_TO_RAD_S if self.field == "rpm" else 1.0
        self.k: float | None = None
        self.k_t: float | None = None  # k * mass, where the mass is known

    @staticmethod
    def _gravity(meta: Mapping[str, Any]) -> float:
        return float((meta.get("vehicle") or {}).get("gravity", 9.80665))

    def _parts(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.asarray(x[:, self.motors], dtype=np.float64) * self.scale
        s = (w**2).sum(axis=1)
        r = np.asarray(x[:, self.rot], dtype=np.float64).reshape(-1, 3, 3)
        return s, r

    def fit(self, xs, ys, on_ground, metas) -> RotorSpeedThrustBaseline:
        num = den = 0.0
        masses = []
        for x, y, og, meta in zip(xs, ys, on_ground, metas, strict=True):
            s, r = self._parts(x)
            g = self._gravity(meta)
            # body-z specific force from the target: (R^T (A - g e3))_z = -k s
            f = np.einsum("nji,nj->ni", r, np.asarray(y, np.float64) - np.array([0.0, 0.0, g]))[:, 2]
            air = np.asarray(og) < 0.5
            num += float(np.sum(-f[air] * s[air]))
            den += float(np.sum(s[air] ** 2))
            mass = (meta.get("vehicle") or {}).get("mass")
            if mass is not None:
                masses.append(float(mass))
        if den <= 0:
            raise FeatureError("rotor-speed thrust baseline: no training samples in the air")
        self.k = num / den
        if masses and np.allclose(masses, masses[0]):
            self.k_t = self.k * masses[0]
        return self

    def predict(self, x: np.ndarray, meta: Mapping[str, Any]) -> np.ndarray:
        s, r = self._parts(x)
        body = np.zeros((len(s), 3))
        body[:, 2] = -self.k * s
        return np.einsum("nij,nj->ni", r, body) + np.array([0.0, 0.0, self._gravity(meta)])

    def description(self) -> str:
        unit = "(m/s^2)/(rad/s)^2" if self.field == "rpm" else "m/s^2 per PWM^2"
        var = "omega" if self.field == "rpm" else "pwm"
        text = f"thrust from {var}^2: A = g e3 - R e3 k sum {var}_i^2, k = {self.k:.4g} {unit}"
        if self.k_t is not None:
            text += f" (k_T = k m = {self.k_t:.4g} N/{'(rad/s)^2' if self.field == 'rpm' else 'PWM^2'})"
        return text + ", fitted in the air"


class MotorThresholdBaseline(CommandThresholdBaseline):
    """On the ground when the mean rotor speed or PWM is below a train-split threshold."""

    def __init__(self, defn: Mapping[str, Any]):
        field = motor_channel(defn)
        if field is None:
            raise FeatureError(f"definition '{defn['name']}' reads no esc.rpm or esc.pwm channel")
        self.channel = f"esc.{field}_mean"
        self.col = _columns(defn, self.channel, 1)[0]
        self.threshold = None
