"""The paper's three networks (Sec. III-B/C/D), in plain torch, and their registry.

Every network maps a window ``x`` of shape ``(batch, steps, channels)`` (standardised features on
the 100 Hz clock, :mod:`estimators.features`) to one output per window: the estimate at the
window's *last* step (its end time). Shapes follow the paper:

* velocity: 2 x Conv1d(16 filters, kernel 5, stride 1, "same" zero padding, ReLU) + 2 stacked
  GRU(16) + Linear(16 -> 3), the body-frame (FRD) velocity;
* acceleration: 2 x Conv1d(5 filters, kernel 12, "same", ReLU) + 2 stacked GRU(12), last output,
  + Linear(12 -> 3), the inertial (NED) acceleration;
* status: Conv1d(4 filters, kernel 5, "same", ReLU) + GRU(6), last output, + Linear(6 -> 2) and
  softmax: (in the air, on the ground) probabilities.

Choices the paper leaves open, made here:

* Which step of the GRU sequence is the estimate: the last one, for all three networks. The paper
  says "return only the last output" for the acceleration and status networks; for the velocity
  network it does not say, and the last step is the only causal choice (the estimate at time
  ``t`` uses samples up to ``t``, as the observer needs), and the one consistent with the others.
* "Same" padding with an even kernel (12): zeros are added 5 before and 6 after the window (torch's
  ``padding="same"``, which puts the extra zero at the end), so output step ``j`` sees inputs
  ``j-5 .. j+6``. For odd kernels (5) it is 2 and 2.
* Activations: ReLU after every convolution (the paper states it for each Conv1d); the GRU's own
  gates (sigmoid, tanh); no activation on the output layer of the regressors.
* The status output: 2 classes (index 0 in the air, 1 on the ground) with softmax. During training
  the network returns logits and the loss is the cross-entropy (log-softmax inside the loss, the
  numerically safe equivalent); :meth:`StatusNet.probabilities` applies the softmax.
* Regression targets are standardised with the train split's mean and standard deviation (saved
  with the model) and the loss is the mean squared error in those units; initialisation is torch's
  default; no dropout or batch normalisation (the paper names none).
* Convolutions use bias terms (the paper does not say; torch's default).

Registry: :data:`NETWORKS` maps a name to a :class:`NetworkSpec` (module class, its keyword
arguments, the feature definition it reads, the task). Adding a network is one class and one
entry.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn


def same_conv(in_channels: int, out_channels: int, kernel: int) -> nn.Sequential:
    """Conv1d (stride 1) with "same" zero padding: ``(kernel - 1) // 2`` zeros before the window and
    the rest after it (5 and 6 for kernel 12; torch's ``padding="same"`` rule, written out so that
    even kernels need no copy inside torch)."""
    left = (kernel - 1) // 2
    return nn.Sequential(
        nn.ConstantPad1d((left, kernel - 1 - left), 0.0), nn.Conv1d(in_channels, out_channels, kernel)
    )


class VelocityNet(nn.Module):
    """2 x Conv1d(16, k=5, same, ReLU) -> GRU(16) x 2 -> Linear(3) at the last step."""

    def __init__(self, in_channels: int, filters: int = 16, kernel: int = 5, hidden: int = 16, out: int = 3):
        super().__init__()
        self.conv = nn.Sequential(
            same_conv(in_channels, filters, kernel),
            nn.ReLU(),
            same_conv(filters, filters, kernel),
            nn.ReLU(),
        )
        self.gru = nn.GRU(filters, hidden, num_layers=2, batch_first=True)
        self.head = nn.Linear(hidden, out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv(x.transpose(1, 2)).transpose(1, 2)  # (batch, steps, filters)
        seq, _ = self.gru(h)
        return self.head(seq[:, -1])


class AccelerationNet(VelocityNet):
    """2 x Conv1d(5, k=12, same, ReLU) -> GRU(12) x 2, last output -> Linear(3)."""

    def __init__(self, in_channels: int, filters: int = 5, kernel: int = 12, hidden: int = 12, out: int = 3):
        super().__init__(in_channels, filters, kernel, hidden, out)


class StatusNet(nn.Module):
    """Conv1d(4, k=5, same, ReLU) -> GRU(6), last output -> Linear(2) (softmax in ``probabilities``)."""

    def __init__(self, in_channels: int, filters: int = 4, kernel: int = 5, hidden: int = 6, out: int = 2):
        super().__init__()
        self.conv = nn.Sequential(same_conv(in_channels, filters, kernel), nn.ReLU())
        self.gru = nn.GRU(filters, hidden, num_layers=1, batch_first=True)
        self.head = nn.Linear(hidden, out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (batch, 2): class 0 in the air, class 1 on the ground."""
        h = self.conv(x.transpose(1, 2)).transpose(1, 2)
        seq, _ = self.gru(h)
        return self.head(seq[:, -1])

    def probabilities(self, x: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.forward(x), dim=-1)


@dataclass(frozen=True)
class NetworkSpec:
    """A registered network: its module class and arguments, feature definition and task.

    ``task`` is ``"regression"`` (MSE on standardised targets) or ``"classification"`` (cross-entropy
    on integer labels). ``output`` names the field of the ``network`` stream it fills.
    ``loss_weights`` (regression): a weight per output axis of the standardised MSE (None: equal).

    The velocity network weighs its vertical axis 0.1 (the paper gives no loss). With equal weights
    the vertical axis, the hardest (the vertical anemometers sit in the rotors' downwash), dominates
    the standardised loss: on the validation split of the shipped models' dataset (``aio
    generate --flights 20 --duration 180 --seed 14``) the in-air MAE x/y/z was 0.076 / 0.067 /
    0.180 m/s with equal weights (patience 8), 0.061 / 0.048 / 0.183 with (1, 1, 0.25) and
    0.052 / 0.043 / 0.181 with (1, 1, 0.1) (patience 12, the default since); lower or higher
    learning rates (max 3e-3, 1e-3, equal weights) gave 0.076 / 0.065 / 0.177 and 0.084 / 0.072 /
    0.181. The observer anchors the vertical to the barometer and nothing anchors the horizontal, so the
    horizontal axes are the ones that set the odometry's drift.
    """

    name: str
    module: type[nn.Module]
    definition: str
    task: str
    output: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    loss_weights: tuple[float, ...] | None = None

    def build(self, in_channels: int, **overrides: Any) -> nn.Module:
        return self.module(in_channels, **{**dict(self.kwargs), **overrides})

    def architecture(self, in_channels: int) -> dict[str, Any]:
        """JSON description saved with a model (enough to rebuild the module)."""
        return {"class": self.module.__name__, "in_channels": in_channels, "kwargs": dict(self.kwargs)}


#: name -> spec. The order is the training order of ``aio train``.
NETWORKS: dict[str, NetworkSpec] = {
    "velocity": NetworkSpec(
        "velocity", VelocityNet, "velocity", "regression", "velocity_body", loss_weights=(1.0, 1.0, 0.1)
    ),
    "acceleration": NetworkSpec(
        "acceleration", AccelerationNet, "acceleration", "regression", "acceleration"
    ),
    "status": NetworkSpec("status", StatusNet, "status", "classification", "on_ground_probability"),
}


def parameter_count(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
