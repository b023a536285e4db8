"""vservo.Ekf against `vservo run` of a pose-estimation scenario with the EKF: the same
frames through the filter give the trace's numbers to their last printed digit.

The run's frames are reproduced exactly without reading them back: the path moves the
target in translation only (no rotation: a rotation by the identity quaternion leaves a
point's coordinates untouched), the noise is zero (no random draw), and the projection
`fx·X/Z + cx` is computed in the same order as vservo's `Intrinsics::project`."""

import csv
import json
import math

import numpy as np
import pytest

import vservo
from conftest import IRREGULAR_POINTS, SCENARIO_CAMERA, intrinsics_of, run_cli

POSE = ["X", "Y", "Z", "roll", "pitch", "yaw"]
CAMERA = SCENARIO_CAMERA
POINTS = IRREGULAR_POINTS
PATH = {
    "mean_xyz": [0.02, -0.01, 0.7],
    "mean_rpy_deg": [0, 0, 0],
    "amplitude_xyz": [0.08, 0.05, 0.15],
    "amplitude_rpy_deg": [0, 0, 0],
    "period_s": [3, 2.5, 4, 10, 10, 10],
    "phase_deg": [0, 90, 30, 0, 0, 0],
}
PERIOD = 0.05
EKF = {"r": 50, "q": 0.002, "initial_position_std": 0.02}


def intrinsics():
    return intrinsics_of(CAMERA)


def frame(step):
    """The run's pixels at `step`: `SinusoidPath::pose_vector` and `Intrinsics::project`."""
    time = step * PERIOD
    t = [
        PATH["mean_xyz"][i]
        + PATH["amplitude_xyz"][i]
        * math.sin(math.tau * time / PATH["period_s"][i] + math.radians(PATH["phase_deg"][i]))
        for i in range(3)
    ]
    fx, fy, cx, cy = intrinsics()
    pc = np.asarray(POINTS) + np.asarray(t)
    return np.column_stack([fx * pc[:, 0] / pc[:, 2] + cx, fy * pc[:, 1] / pc[:, 2] + cy])


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    """`vservo run` of the scenario: its trace's rows."""
    d = tmp_path_factory.mktemp("ekf_run")
    scenario = {
        "name": "python_ekf",
        "seed": 1,
        "period": PERIOD,
        "camera": CAMERA,
        "target": {"points": POINTS},
        "noise": {"sigma": 0},
        "estimators": ["ekf"],
        "estimator_params": {"ekf": EKF},
        "pose_estimation": {"duration": 3.0, "path": PATH},
    }
    (d / "scenario.json").write_text(json.dumps(scenario))
    done = run_cli(
        ["run", d / "scenario.json", "--out", d / "run.rrd", "--trace", d / "trace.csv", "--metrics", d / "m.json"]
    )
    assert done.returncode == 0, done.stderr
    with open(d / "trace.csv", newline="") as f:
        return list(csv.DictReader(f))


def printed(result):
    """The trace's text of an estimate: `{:.9}` of X, Y, Z, roll, pitch, yaw."""
    return [f"{v:.9f}" for v in [*result.t, *result.rpy]]


def test_the_ekf_reproduces_the_runs_trace(trace):
    assert len(trace) == 61
    ekf = vservo.Ekf(intrinsics(), POINTS, PERIOD, r=EKF["r"], q=EKF["q"], params={"ekf": EKF})
    for row in trace:
        step = int(row["step"])
        # the frame is the run's: its true pose is the trace's
        assert [float(row[f"true_{c}"]) for c in POSE[3:]] == [0.0] * 3
        r = ekf.update(frame(step))
        assert printed(r) == [row[f"ekf_{c}"] for c in POSE], f"step {step}"
        assert r.method == "ekf" and r.iterations == (0 if step == 0 else 1)


def test_the_tuning_reaches_the_filter(trace):
    """Each of r, q, period and the params dict changes what the filter prints: the
    comparison above would catch one that did not reach it."""
    last = [trace[-1][f"ekf_{c}"] for c in POSE]

    def run(**kwargs):
        args = dict(r=EKF["r"], q=EKF["q"], params={"ekf": EKF}, period=PERIOD)
        args.update(kwargs)
        period = args.pop("period")
        ekf = vservo.Ekf(intrinsics(), POINTS, period, **args)
        for step in range(len(trace)):
            r = ekf.update(frame(step))
        return printed(r)

    assert run() == last
    assert run(r=1000) != last
    assert run(q=0.01) != last
    assert run(period=0.04) != last
    assert run(params=None) != last  # initial_position_std back to 0.01
    # without r and q the params' (the paper's 1000 and 0.01 when the dict has none)
    assert run(r=None, q=None, params={"ekf": {"initial_position_std": 0.02}}) != last


def test_the_twist_is_the_cameras_motion_in_its_own_frame():
    """With the camera's true twist as the control input the prediction follows a sudden
    motion at once; without it the filter lags. A twist read in another order ([ω, v]) or
    frame (the target's motion instead of the camera's) predicts worse than none."""
    fx, fy, cx, cy = K = (700.0, 650.0, 620.0, 500.0)
    points = np.asarray(POINTS)
    period = 0.04

    def pixels(t):
        pc = points + t
        return np.column_stack([fx * pc[:, 0] / pc[:, 2] + cx, fy * pc[:, 1] / pc[:, 2] + cy])

    # the target still for 10 frames, then the camera moves at v = (0.3, -0.2, 0.1) m/s:
    # the target, seen from the camera, moves at −v
    v = np.array([0.3, -0.2, 0.1])
    positions = [np.array([0.0, 0.0, 0.8])] * 10
    for _ in range(10):
        positions.append(positions[-1] - v * period)

    def error(twist_of):
        ekf = vservo.Ekf(K, points, period, r=1.0, q=1e-4)
        worst = 0.0
        for k, t in enumerate(positions):
            r = ekf.update(pixels(t), twist=twist_of(k))
            if k >= 10:
                worst = max(worst, float(np.linalg.norm(r.t - t)))
        return worst

    moving = lambda k: np.concatenate([v, np.zeros(3)]) if k >= 10 else np.zeros(6)  # noqa: E731
    with_twist = error(moving)
    without = error(lambda k: None)
    swapped = error(lambda k: np.roll(moving(k), 3))
    target_motion = error(lambda k: -moving(k))
    assert with_twist < 0.2 * without, (with_twist, without)
    assert swapped > with_twist and target_motion > without, (swapped, target_motion, without)


def test_ids_select_the_features_seen_and_none_predicts():
    K = intrinsics()
    full = vservo.Ekf(K, POINTS, PERIOD)
    part = vservo.Ekf(K, POINTS, PERIOD)
    subset = vservo.Ekf(K, [POINTS[i] for i in (0, 2, 3, 5, 6)], PERIOD)
    for step in range(5):
        px = frame(step)
        full.update(px)
        a = part.update(px[[0, 2, 3, 5, 6]], ids=[0, 2, 3, 5, 6])
        b = subset.update(px[[0, 2, 3, 5, 6]])
        assert a.to_dict() == b.to_dict()
    predicted = part.update(np.zeros((0, 2)), ids=[])
    assert predicted.reprojection_rms_px is None and predicted.iterations == 0
    assert full.initialised
    full.reset()
    assert not full.initialised
    first = full.update(frame(0))
    assert first.iterations == 0  # initialised again from EPnP
    assert first.to_dict() | {"method": "epnp"} == vservo.estimate("epnp", K, POINTS, frame(0)).to_dict()


def test_bad_ekf_arguments_raise():
    K = intrinsics()
    with pytest.raises(ValueError, match=r"^period: expected a positive number of seconds, got 0$"):
        vservo.Ekf(K, POINTS, 0.0)
    with pytest.raises(ValueError, match=r"^period: .* got NaN$"):
        vservo.Ekf(K, POINTS, float("nan"))
    with pytest.raises(TypeError):
        vservo.Ekf(K, POINTS, "0.04")
    with pytest.raises(ValueError, match=r"^r: expected a positive number, got -1$"):
        vservo.Ekf(K, POINTS, 0.04, r=-1.0)
    with pytest.raises(ValueError, match=r"^q: expected a non-negative number, got -0.5$"):
        vservo.Ekf(K, POINTS, 0.04, q=-0.5)
    with pytest.raises(ValueError, match=r"^params.ekf.initial_angle_std: expected a positive number, got 0$"):
        vservo.Ekf(K, POINTS, 0.04, params={"ekf": {"initial_angle_std": 0}})
    with pytest.raises(ValueError, match=r"^params.ekf.init: unknown variant `sqpnp`"):
        vservo.Ekf(K, POINTS, 0.04, params={"ekf": {"init": "sqpnp"}})
    ekf = vservo.Ekf(K, POINTS, 0.04)
    with pytest.raises(ValueError, match=r"^image_points: 6 image points but 7 object points$"):
        ekf.update(frame(0)[:6])
    with pytest.raises(ValueError, match=r"^ids: 7 is not the index of one of the 7 object points$"):
        ekf.update(frame(0)[:2], ids=[0, 7])
    with pytest.raises(ValueError, match=r"^ids: -1 is not"):
        ekf.update(frame(0)[:2], ids=[0, -1])
    with pytest.raises(ValueError, match=r"^image_points: 2 image points but 3 ids$"):
        ekf.update(frame(0)[:2], ids=[0, 1, 2])
    with pytest.raises(vservo.EstimateError, match=r"^ekf needs at least 4 correspondences, got 3$"):
        ekf.update(frame(0)[:3], ids=[0, 1, 2])
    ekf.update(frame(0))
    with pytest.raises(ValueError, match=r"^twist: expected finite numbers, got NaN$"):
        ekf.update(frame(1), twist=[0, 0, float("nan"), 0, 0, 0])
    with pytest.raises(ValueError, match=r"^twist: expected a \(6,\) array .* got shape \(3,\)$"):
        ekf.update(frame(1), twist=[0, 0, 1])
    with pytest.raises(TypeError, match=r"^twist: "):
        ekf.update(frame(1), twist=["a"] * 6)
    # a refused call leaves the filter as it was
    again = vservo.Ekf(K, POINTS, 0.04)
    again.update(frame(0))
    assert ekf.update(frame(1)).to_dict() == again.update(frame(1)).to_dict()
