"""Attribution by simulated span signatures (:mod:`eval.gap.signature`): logs without motors.

Pseudo-real flights of the NeuroMHE preset hover with the turbulent wake of a vehicle overhead
(``overhead_downwash`` with its turbulence, wake speed 4 m/s, fresh seeds) and no motor stream, as
NeuroMHE's PX4 exports have none; the span is the wake's. The attribution must name the wake,
find its speed, and claim nothing on a flight without a wake over the same span.
"""

from __future__ import annotations

import pytest

from eval.gap import signature as sig
from eval.gap.candidates import CANDIDATES
from eval.gap.replay import replay
from eval.gap.selftest import _deep_merge
from flightlog import Flight
from sim.dataset import GenerateConfig, fly_one

WAKE, SPAN = 4.0, (14.0, 26.0)


def pseudo_real(seed: int, wake: float | None) -> Flight:
    vehicle: dict = {}
    effects = ""
    if wake is not None:
        frag = CANDIDATES["overhead_downwash"].sim_config(
            {"wake_speed": wake, "t_start": SPAN[0], "t_end": SPAN[1]}, None
        )
        turb = {"turbulence_intensity": sig.TURBULENCE_INTENSITY, "turbulence_seed": seed}
        frag = _deep_merge(frag, {"vehicle": {"overhead_downwash": turb}})
        vehicle, effects = frag["vehicle"], frag["effects"]
    cfg = GenerateConfig(
        flights=1,
        duration=40.0,
        seed=seed,
        plan="hover",
        effects=effects,
        vehicle=vehicle,
        vehicle_preset="neuromhe",
    )
    f = fly_one(cfg, 0, overlap_sensors=False)
    # the logs have no motor stream: the replay must do without
    return Flight({k: v for k, v in f.streams.items() if k != "esc"}, f.metadata)


def spans_of(*flights):
    return [
        (replay(f, None, list(sig.SIGNATURE_CHANNELS), name=f"f{i}"), *SPAN) for i, f in enumerate(flights)
    ]


@pytest.fixture(scope="module")
def named():
    fit, held = spans_of(pseudo_real(101, WAKE)), spans_of(pseudo_real(102, WAKE))
    return sig.attribute_spans(fit, held, "neuromhe", candidates=["overhead_downwash", "wind"], seed=0)


def test_the_turbulent_wake_is_named_with_its_speed(named):
    assert not named.unexplained and named.claims[0]["effect"] == "overhead_downwash"
    c = named.claims[0]
    assert c["params"]["wake_speed"] == pytest.approx(WAKE, rel=0.2)
    assert c["heldout_explained"] > 0.7
    # a candidate without a span is not flown: it cannot make one
    why = {t["effect"]: t.get("why", "") for t in named.tried}
    assert "no t_start, t_end" in why["wind"]
    # the wake rolls and pitches the vehicle: the 5-20 Hz rates rise inside the span, not yaw
    s = named.heldout[0]
    rise = {k: s.cells[k] / s.scale[k] for k in s.cells}
    assert rise[("gyro_x", "5-20")] > 1.0 and rise[("gyro_y", "5-20")] > 1.0
    assert abs(rise[("gyro_z", "5-20")]) < 0.5 * rise[("gyro_x", "5-20")]
    assert len(c["decided_by"]) == 4
    at = sig.as_attribution(named)
    assert at.claims[0].effect == "overhead_downwash" and at.claims[0].confidence == 1.0
    sh = sig.shrink_of(named)
    assert sh["ratio"] < 0.5 and set(sh) == {"metric", "before", "after", "ratio"}
    # the report's figure of the signatures, measured beside simulated
    from types import SimpleNamespace

    from eval.gap.report import _signature_png

    assert len(c["cells"]) == len(named.heldout[0].cells)
    png = _signature_png(SimpleNamespace(attribution=at))
    assert png is not None and png.startswith(b"\x89PNG")


def test_no_wake_no_claim():
    calm = spans_of(pseudo_real(103, None), pseudo_real(104, None))
    a = sig.attribute_spans(calm[:1], calm[1:], "neuromhe", candidates=["overhead_downwash"], seed=0)
    assert a.unexplained and not a.claims


def test_a_claim_without_held_out_flights_prints():
    """The command's one-line summary of a claim whose ``heldout_explained`` is null (a span
    claim fitted on the only usable flight)."""
    from eval.cli_gap import claim_text

    assert claim_text({"effect": "overhead_downwash", "rotor": None, "heldout_explained": None}) == (
        "overhead_downwash (no flight held out)"
    )
    assert claim_text({"effect": "rotor_thrust_loss", "rotor": "m3", "heldout_explained": 0.5}) == (
        "rotor_thrust_loss on m3 (50% of the held-out residual)"
    )
