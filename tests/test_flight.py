"""The Flight data model: validation, slicing, resampling, windows, frames, require.

Expected values come from closed-form cases (linear signals, half-angle rotations, known poses)
computed here independently of the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightlog import (
    FieldSpec,
    Flight,
    MissingStreamError,
    Stream,
    ValidationError,
    sliding_windows,
    uniform_clock,
)
from flightlog import frames as fr
from flightlog.resample import resample_field


def imu_stream(n: int = 10, rate: float = 100.0, **overrides) -> Stream:
    t = np.arange(n) / rate
    fields = {"accel": np.zeros((n, 3)), "gyro": np.ones((n, 3))}
    specs = {"accel": FieldSpec("m/s^2", "frd"), "gyro": FieldSpec("rad/s", "frd")}
    fields.update(overrides.pop("fields", {}))
    specs.update(overrides.pop("specs", {}))
    return Stream(overrides.pop("name", "imu"), overrides.pop("t", t), fields, specs)


# ---------------------------------------------------------------------------- hand-made quaternions
def quat_axis_angle(axis, angle: float) -> np.ndarray:
    """(w, x, y, z) of a rotation by ``angle`` about the unit ``axis`` (right-hand rule)."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p * q, (w, x, y, z)."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q v q* for a unit quaternion q (body -> inertial)."""
    qv = np.concatenate([[0.0], v])
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return quat_mul(quat_mul(q, qv), conj)[1:]


def same_rotation(q1: np.ndarray, q2: np.ndarray, atol: float = 1e-12) -> bool:
    """q and -q are the same rotation."""
    return bool(np.allclose(q1, q2, atol=atol) or np.allclose(q1, -q2, atol=atol))


# ---------------------------------------------------------------------------- validation
class TestValidation:
    def test_valid_stream_properties(self):
        s = imu_stream(n=11, rate=100.0)
        assert len(s) == 11
        assert s.duration == pytest.approx(0.1)
        assert s.rate_hz == pytest.approx(100.0)
        assert s.t.dtype == np.float64

    @pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
    def test_non_finite_field_names_stream_and_field(self, bad):
        gyro = np.ones((10, 3))
        gyro[4, 2] = bad
        with pytest.raises(ValidationError) as err:
            imu_stream(fields={"gyro": gyro})
        msg = str(err.value)
        assert "'imu'" in msg and "'gyro'" in msg and "sample 4" in msg
        assert "\n" not in msg

    def test_non_finite_float32_field(self):
        flow = np.zeros((10, 4), dtype=np.float32)
        flow[9, 0] = np.float32("nan")
        with pytest.raises(ValidationError, match=r"'anemometer' field 'flow'.*sample 9"):
            Stream("anemometer", np.arange(10.0), {"flow": flow}, {"flow": FieldSpec("m/s", "sensor")})

    def test_nan_time(self):
        t = np.arange(10.0)
        t[3] = np.nan
        with pytest.raises(ValidationError, match=r"stream 'imu'.*'t'.*not finite at sample 3"):
            imu_stream(t=t)

    @pytest.mark.parametrize("dup", ["equal", "decreasing"])
    def test_non_monotonic_time(self, dup):
        t = np.arange(10.0) / 100
        t[6] = t[5] if dup == "equal" else t[4]
        with pytest.raises(ValidationError) as err:
            imu_stream(t=t)
        msg = str(err.value)
        assert "stream 'imu'" in msg and "'t'" in msg and "strictly increasing at sample 6" in msg

    def test_length_mismatch(self):
        with pytest.raises(ValidationError, match=r"stream 'imu' field 'accel': has 9 samples, time has 10"):
            imu_stream(fields={"accel": np.zeros((9, 3))})

    def test_unknown_unit(self):
        with pytest.raises(ValidationError, match=r"stream 'imu' field 'gyro': unknown unit 'deg/s'"):
            imu_stream(specs={"gyro": FieldSpec("deg/s", "frd")})

    def test_unknown_frame_and_interp(self):
        with pytest.raises(ValidationError, match=r"field 'gyro': unknown frame 'xyz'"):
            imu_stream(specs={"gyro": FieldSpec("rad/s", "xyz")})
        with pytest.raises(ValidationError, match=r"field 'gyro': unknown interpolation 'cubic'"):
            imu_stream(specs={"gyro": FieldSpec("rad/s", "frd", "cubic")})

    @pytest.mark.parametrize("shape", [(10, 3), (10,), (10, 4, 1)])
    def test_bad_quaternion_shape(self, shape):
        with pytest.raises(
            ValidationError, match=r"stream 'attitude' field 'q': a quaternion field needs shape"
        ):
            Stream(
                "attitude", np.arange(10.0), {"q": np.ones(shape)}, {"q": FieldSpec("1", "body->ned", "quat")}
            )

    def test_fields_and_specs_disagree(self):
        with pytest.raises(ValidationError, match=r"stream 'imu'.*disagree.*'mag'"):
            Stream("imu", np.arange(3.0), {"accel": np.zeros((3, 3))}, {"accel": "m/s^2", "mag": "gauss"})

    def test_non_numeric_field(self):
        with pytest.raises(ValidationError, match=r"field 'label': is not numeric"):
            Stream("x", np.arange(3.0), {"label": np.array(["a", "b", "c"])}, {"label": "label"})

    def test_empty_and_named_badly(self):
        with pytest.raises(ValidationError, match="has no samples"):
            Stream("imu", np.array([]), {"a": np.array([])}, {"a": "m"})
        with pytest.raises(ValidationError, match="invalid stream name"):
            imu_stream(name="a/b")

    def test_flight_metadata_must_be_json(self):
        with pytest.raises(ValidationError, match="metadata is not JSON-serialisable"):
            Flight([imu_stream()], {"bad": object()})

    def test_flight_name_mismatch(self):
        with pytest.raises(ValidationError, match="stored under 'baro' is named 'imu'"):
            Flight({"baro": imu_stream()})

    def test_malformed_spec_mapping(self):
        with pytest.raises(ValidationError, match=r"stream 'imu' field 'gyro': invalid spec"):
            imu_stream(specs={"gyro": {"unit": "rad/s", "units": "rad/s"}})

    def test_fieldspec_coercion(self):
        assert FieldSpec.coerce("m") == FieldSpec("m", "", "linear")
        assert FieldSpec.coerce("bool").interp == "hold"
        assert FieldSpec.coerce({"unit": "rad/s", "frame": "frd"}) == FieldSpec("rad/s", "frd")


# ---------------------------------------------------------------------------- require / access
class TestRequire:
    def test_require_lists_every_missing_item(self, make_flight):
        f = make_flight(streams=["imu", "baro"])
        f.require("imu", "imu.accel", "baro.pressure")  # all present: no error
        with pytest.raises(MissingStreamError) as err:
            f.require("imu.accel", "anemometer", "imu.rpm", "esc.command", "baro")
        msg = str(err.value)
        for item in ("anemometer", "imu.rpm", "esc.command"):
            assert item in msg
        assert "missing" in msg and "imu.accel," not in msg
        assert "\n" not in msg

    def test_getitem_names_what_exists(self, make_flight):
        f = make_flight(streams=["imu"])
        with pytest.raises(MissingStreamError, match=r"no stream 'esc' \(has imu\)"):
            f["esc"]
        with pytest.raises(MissingStreamError, match=r"stream 'imu' has no field 'rpm'"):
            f["imu"]["rpm"]
        assert f["imu"]["t"] is f["imu"].t


# ---------------------------------------------------------------------------- slicing
class TestSlicing:
    def test_stream_slice_is_inclusive(self):
        s = imu_stream(n=10, rate=10.0)  # t = 0.0 .. 0.9
        part = s.slice(0.2, 0.5)
        np.testing.assert_array_equal(part.t, s.t[2:6])
        np.testing.assert_array_equal(part["gyro"], s["gyro"][2:6])
        assert s.slice(None, 0.0).t.tolist() == [0.0]

    def test_stream_slice_empty_raises(self):
        with pytest.raises(ValidationError, match="no samples between"):
            imu_stream(n=10, rate=10.0).slice(0.21, 0.29)

    def test_flight_slice_drops_empty_streams(self, make_flight):
        f = make_flight(duration_s=1.0, streams=["imu", "battery"])
        part = f.slice(0.101, 0.104)  # imu (400 Hz) has a sample at 0.1025; battery (100 Hz) none
        assert list(part.streams) == ["imu"]
        assert np.all((part["imu"].t >= 0.101) & (part["imu"].t <= 0.104))
        assert part.metadata == f.metadata

    def test_shift_with_without(self, make_flight):
        f = make_flight(streams=["imu", "baro"])
        s = f["imu"].shift(2.5)
        np.testing.assert_array_equal(s.t, f["imu"].t + 2.5)
        g = f.with_stream(s).without("baro")
        assert list(g.streams) == ["imu"] and g["imu"].t[0] == f["imu"].t[0] + 2.5
        assert "baro" in f  # the original is unchanged


# ---------------------------------------------------------------------------- resampling
class TestResample:
    def test_linear_exact_on_linear_signals(self):
        rng = np.random.default_rng(1)
        t = np.cumsum(rng.uniform(0.001, 0.01, 200))
        a, b = np.array([1.0, -2.0, 0.5]), np.array([3.0, 0.25, -7.0])
        s = Stream("x", t, {"v": a + b * t[:, None]}, {"v": FieldSpec("m", "ned")})
        t_new = np.linspace(t[0], t[-1], 333)
        out = s.resample(t_new)
        np.testing.assert_allclose(out["v"], a + b * t_new[:, None], rtol=0, atol=1e-12)
        assert out["v"].shape == (333, 3)

    def test_linear_holds_beyond_the_ends(self):
        t = np.array([1.0, 2.0])
        v = np.array([10.0, 20.0])
        out = resample_field(t, v, np.array([0.0, 1.5, 3.0]), "linear")
        np.testing.assert_array_equal(out, [10.0, 15.0, 20.0])

    def test_linear_keeps_trailing_shape(self):
        t = np.arange(5.0)
        v = np.arange(5.0)[:, None, None] * np.ones((5, 2, 3))
        out = resample_field(t, v, np.array([0.5, 3.25]), "linear")
        assert out.shape == (2, 2, 3)
        np.testing.assert_allclose(out[:, 0, 0], [0.5, 3.25])

    def test_hold_picks_the_previous_sample(self):
        t = np.array([0.0, 1.0, 2.0])
        cmd = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
        t_new = np.array([-1.0, 0.0, 0.999, 1.0, 1.5, 2.0, 5.0])
        out = resample_field(t, cmd, t_new, "hold")
        expected_rows = [0, 0, 0, 1, 1, 2, 2]
        np.testing.assert_array_equal(out, cmd[expected_rows])

    def test_hold_keeps_dtype_of_flags(self):
        s = Stream(
            "truth",
            np.arange(4.0),
            {"on_ground": np.array([True, True, False, False])},
            {"on_ground": "bool"},
        )
        out = s.resample(np.array([0.5, 1.5, 2.5]))
        assert out["on_ground"].dtype == np.bool_
        assert out["on_ground"].tolist() == [True, True, False]

    @pytest.mark.parametrize("theta", [0.3, 1.2, 2.5])
    def test_slerp_halfway_is_the_half_angle_rotation(self, theta):
        axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
        q0 = quat_axis_angle([0.0, 0.0, 1.0], 0.7)  # some start attitude
        q1 = quat_mul(q0, quat_axis_angle(axis, theta))  # rotated further by theta about body axis
        s = Stream(
            "attitude",
            np.array([0.0, 1.0]),
            {"q": np.stack([q0, q1])},
            {"q": FieldSpec("1", "body->ned", "quat")},
        )
        q_half = s.resample(np.array([0.5]))["q"][0]
        expected = quat_mul(q0, quat_axis_angle(axis, theta / 2))
        assert same_rotation(q_half, expected, atol=1e-12)
        assert np.linalg.norm(q_half) == pytest.approx(1.0, abs=1e-12)

    def test_slerp_clamps_and_hits_samples(self):
        q0 = quat_axis_angle([0, 1, 0], 0.0)
        q1 = quat_axis_angle([0, 1, 0], 1.0)
        s = Stream(
            "attitude",
            np.array([0.0, 1.0]),
            {"q": np.stack([q0, q1])},
            {"q": FieldSpec("1", "body->ned", "quat")},
        )
        out = s.resample(np.array([-1.0, 0.0, 1.0, 2.0]))["q"]
        for got, want in zip(out, [q0, q0, q1, q1], strict=True):
            assert same_rotation(got, want)

    def test_flight_arrays_stacks_columns(self, make_flight):
        f = make_flight(duration_s=0.5, streams=["imu", "baro"])
        t = uniform_clock(0.01, 0.4, 100.0)
        arr = f.arrays(t, ["imu.gyro", "baro"])
        assert arr.shape == (t.size, 3 + 2)  # gyro (3) + pressure + temperature
        np.testing.assert_allclose(arr[:, :3], f["imu"].resample(t)["gyro"])

    def test_uniform_clock(self):
        t = uniform_clock(1.0, 2.0, 10.0)
        assert t.size == 11 and t[0] == 1.0 and t[-1] == pytest.approx(2.0)
        with pytest.raises(ValidationError):
            uniform_clock(0.0, 1.0, 0.0)


# ---------------------------------------------------------------------------- windows
class TestWindows:
    @pytest.mark.parametrize(("length", "stride"), [(1, 1), (5, 1), (5, 3), (20, 7), (50, 50)])
    def test_shape_and_content(self, length, stride):
        n, k = 50, 3
        values = np.arange(n * k, dtype=float).reshape(n, k)
        w = sliding_windows(values, length, stride)
        n_win = (n - length) // stride + 1
        assert w.shape == (n_win, length, k)
        for i in range(n_win):
            np.testing.assert_array_equal(w[i], values[i * stride : i * stride + length])

    def test_one_dimensional_input(self):
        w = sliding_windows(np.arange(6), 3, 2)
        assert w.tolist() == [[0, 1, 2], [2, 3, 4]]

    def test_too_short_or_bad_args(self):
        with pytest.raises(ValidationError, match="cannot cut windows of 10 samples from 5"):
            sliding_windows(np.zeros(5), 10)
        with pytest.raises(ValidationError):
            sliding_windows(np.zeros(5), 2, 0)


# ---------------------------------------------------------------------------- frames
class TestFrames:
    def test_enu_ned_and_flu_frd_are_involutions(self):
        v = np.random.default_rng(2).normal(size=(20, 3))
        np.testing.assert_array_equal(fr.ned_from_enu(fr.ned_from_enu(v)), v)
        np.testing.assert_array_equal(fr.frd_from_flu(fr.frd_from_flu(v)), v)
        np.testing.assert_array_equal(fr.ned_from_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
        np.testing.assert_array_equal(fr.frd_from_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])

    def test_matrices_match_the_functions(self):
        v = np.random.default_rng(3).normal(size=(5, 3))
        np.testing.assert_allclose(v @ fr.T_NED_ENU.T, fr.ned_from_enu(v))
        np.testing.assert_allclose(v @ fr.T_FRD_FLU.T, fr.frd_from_flu(v))

    def test_quaternion_order_helpers(self):
        q = np.array([0.1, 0.2, 0.3, 0.4])
        np.testing.assert_array_equal(fr.xyzw_from_wxyz(q), [0.2, 0.3, 0.4, 0.1])
        np.testing.assert_array_equal(fr.wxyz_from_xyzw(fr.xyzw_from_wxyz(q)), q)

    @pytest.mark.parametrize(
        ("q_enu_flu", "q_ned_frd"),
        [
            # level, facing north: ENU yaw +90 deg about up; NED identity
            (quat_axis_angle([0, 0, 1], math.pi / 2), np.array([1.0, 0, 0, 0])),
            # level, facing east: ENU identity; NED yaw +90 deg about down
            (np.array([1.0, 0, 0, 0]), quat_axis_angle([0, 0, 1], math.pi / 2)),
            # facing north, nose 30 deg up: ENU yaw 90 then pitch up (-30 deg about FLU y);
            # NED pitch +30 deg about FRD y (right wing)
            (
                quat_mul(quat_axis_angle([0, 0, 1], math.pi / 2), quat_axis_angle([0, 1, 0], -math.pi / 6)),
                quat_axis_angle([0, 1, 0], math.pi / 6),
            ),
        ],
    )
    def test_known_poses(self, q_enu_flu, q_ned_frd):
        got = fr.q_ned_frd_from_q_enu_flu(q_enu_flu)
        assert same_rotation(got, q_ned_frd)
        assert got[0] >= 0.0  # canonical sign
        back = fr.q_enu_flu_from_q_ned_frd(got)
        assert same_rotation(back, q_enu_flu)

    def test_nose_up_pose_points_the_nose_up(self):
        q_ned = quat_axis_angle([0, 1, 0], math.pi / 6)
        nose = fr.rotate_to_inertial(q_ned[None], np.array([[1.0, 0.0, 0.0]]))[0]
        np.testing.assert_allclose(nose, [math.cos(math.pi / 6), 0.0, -math.sin(math.pi / 6)], atol=1e-15)

    def test_vectors_rotate_consistently(self):
        rng = np.random.default_rng(4)
        q_enu_flu = rng.normal(size=(50, 4))
        q_enu_flu /= np.linalg.norm(q_enu_flu, axis=1, keepdims=True)
        v_frd = rng.normal(size=(50, 3))
        q_ned_frd = fr.q_ned_frd_from_q_enu_flu(q_enu_flu)
        # the same physical vector expressed both ways
        v_ned_direct = fr.rotate_to_inertial(q_ned_frd, v_frd)
        v_ned_via_enu = fr.ned_from_enu(fr.rotate_to_inertial(q_enu_flu, fr.flu_from_frd(v_frd)))
        np.testing.assert_allclose(v_ned_direct, v_ned_via_enu, atol=1e-12)
        # and against a hand-written Hamilton rotation
        hand = np.array([quat_rotate(q, v) for q, v in zip(q_ned_frd, v_frd, strict=True)])
        np.testing.assert_allclose(v_ned_direct, hand, atol=1e-12)
        np.testing.assert_allclose(fr.rotate_to_body(q_ned_frd, v_ned_direct), v_frd, atol=1e-12)


def test_with_fields_adds_checked_fields_on_the_same_clock():
    t = np.arange(5) * 0.1
    s = Stream("truth", t, {"x": np.arange(5.0)}, {"x": "m"})
    more = s.with_fields({"b": np.ones((5, 3))}, {"b": FieldSpec("m/s^2", "frd")})
    assert set(more.fields) == {"x", "b"} and more.fields["x"] is s.fields["x"] and more.t is s.t
    assert more.specs["b"] == FieldSpec("m/s^2", "frd") and set(s.fields) == {"x"}
    with pytest.raises(ValidationError, match="field 'b': has non-finite"):
        s.with_fields({"b": np.array([0.0, np.nan, 0.0, 0.0, 0.0])}, {"b": "m"})
    with pytest.raises(ValidationError, match="has 4 samples, time has 5"):
        s.with_fields({"b": np.zeros(4)}, {"b": "m"})
    with pytest.raises(ValidationError, match=r"already has fields \['x'\]"):
        s.with_fields({"x": np.zeros(5)}, {"x": "m"})
