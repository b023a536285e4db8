"""vservo.crlb against the bound `vservo sweep` prints (summary.json's `crlb`) at the same
poses, to the last digit, and its covariance against a finite-difference Jacobian."""

import json
import math

import numpy as np
import pytest

import vservo
from conftest import IRREGULAR_POINTS, SCENARIO_CAMERA, cube, intrinsics_of, rotation, run_cli

CAMERA = SCENARIO_CAMERA
POINTS = IRREGULAR_POINTS[:6]


def intrinsics():
    return intrinsics_of(CAMERA)


def nominal_pose(distance_m, off_axis_deg):
    """The sweep's pose of a cell (`sim::sweep::pose::nominal_pose`): facing the camera,
    `distance_m` away, `off_axis_deg` towards +x."""
    a = math.radians(off_axis_deg)
    m = np.eye(4)
    m[0, 3] = distance_m * math.sin(a)
    m[2, 3] = distance_m * math.cos(a)
    return m


@pytest.mark.parametrize("target", ["points", "cube"])
def test_crlb_is_the_bound_the_sweep_prints(tmp_path, target):
    base = {
        "name": "python_crlb_base",
        "camera": CAMERA,
        "target": {"points": POINTS} if target == "points" else {"cube_side": 0.08},
        "estimators": ["epnp"],
        "pose_estimation": {
            "duration": 1.0,
            "path": {
                "mean_xyz": [0, 0, 0.6],
                "mean_rpy_deg": [0, 0, 0],
                "amplitude_xyz": [0, 0, 0],
                "amplitude_rpy_deg": [0, 0, 0],
                "period_s": [1, 1, 1, 1, 1, 1],
                "phase_deg": [0, 0, 0, 0, 0, 0],
            },
        },
    }
    spec = {
        "name": "python_crlb",
        "base": "base.json",
        "experiment": "pose_estimation",
        "estimators": ["epnp"],
        "noise_px": [0, 0.5, 1.3],
        "outlier_fraction": [0],
        "poses": {"count": 1, "distance_m": [0.45, 1.7], "off_axis_deg": [0, 12.5], "rotation_spread_deg": 0},
        "seed": 3,
    }
    (tmp_path / "base.json").write_text(json.dumps(base))
    (tmp_path / "sweep.json").write_text(json.dumps(spec))
    done = run_cli(["sweep", tmp_path / "sweep.json", "--out-dir", tmp_path / "out", "--quiet", "--threads", "1"])
    assert done.returncode == 0, done.stderr
    summary = json.loads(next((tmp_path / "out").rglob("summary.json")).read_text())
    points = POINTS if target == "points" else cube(0.08)
    entries = summary["crlb"]
    assert len(entries) == 2 * 2 * 3
    for e in entries:
        b = vservo.crlb(intrinsics(), nominal_pose(e["distance_m"], e["off_axis_deg"]), points, e["noise_px"])
        assert b.features == len(points)  # every point in view: the sweep's bound is over all
        assert (b.translation_mm, b.rotation_deg) == (e["translation_mm"], e["rotation_deg"]), e
        assert b.sigma_px == e["noise_px"]


def test_the_covariance_is_sigma_squared_over_the_information_of_a_numeric_jacobian():
    """σ²·(JᵀJ)⁻¹ with J by central differences of the projection, the pose perturbed as
    the bound's parametrisation says (t + δt, exp([δθ]×)·R). Measured agreement ~1e-7
    relative; checked to 1e-5."""
    fx, fy, cx, cy = K = (820.0, 610.0, 300.5, 700.25)
    R = rotation([0.3, -0.5, 0.2])
    t = np.array([0.05, -0.03, 0.9])
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = R, t
    points = np.asarray(POINTS)
    sigma = 1.7

    def pixels(R, t):
        pc = points @ R.T + t
        return np.column_stack([fx * pc[:, 0] / pc[:, 2] + cx, fy * pc[:, 1] / pc[:, 2] + cy]).ravel()

    h = 1e-6
    J = np.zeros((2 * len(points), 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        plus = pixels(rotation(d[3:]) @ R, t + d[:3])
        minus = pixels(rotation(-d[3:]) @ R, t - d[:3])
        J[:, k] = (plus - minus) / (2 * h)
    expected = sigma**2 * np.linalg.inv(J.T @ J)
    b = vservo.crlb(K, pose, points, sigma)
    assert b.covariance.shape == (6, 6)
    np.testing.assert_allclose(b.covariance, expected, rtol=1e-5, atol=0)
    assert b.translation_mm == pytest.approx(1e3 * math.sqrt(np.trace(expected[:3, :3])), rel=1e-5)
    assert b.rotation_deg == pytest.approx(math.degrees(math.sqrt(np.trace(expected[3:, 3:]))), rel=1e-5)


def test_bad_poses_and_noise_raise():
    K = intrinsics()
    pose = nominal_pose(0.6, 0)
    with pytest.raises(ValueError, match=r"^the pixel noise must be a finite non-negative number of pixels, got -1$"):
        vservo.crlb(K, pose, POINTS, -1.0)
    with pytest.raises(ValueError, match=r"^the 2 features seen do not determine the 6 pose parameters"):
        vservo.crlb(K, pose, POINTS[:2], 1.0)
    with pytest.raises(ValueError, match=r"^target point 0 is not in front of the camera$"):
        vservo.crlb(K, nominal_pose(0.01, 0), POINTS, 1.0)
    skewed = pose.copy()
    skewed[0, 1] = 0.01
    with pytest.raises(ValueError, match=r"^camera_from_target: the upper-left 3×3 block is not a rotation"):
        vservo.crlb(K, skewed, POINTS, 1.0)
    mirrored = pose.copy()
    mirrored[0, 0] = -1
    with pytest.raises(ValueError, match=r"not a rotation .* det = -1"):
        vservo.crlb(K, mirrored, POINTS, 1.0)
    bottom = pose.copy()
    bottom[3, 0] = 1
    with pytest.raises(ValueError, match=r"^camera_from_target: the last row must be \[0, 0, 0, 1\]"):
        vservo.crlb(K, bottom, POINTS, 1.0)
    with pytest.raises(ValueError, match=r"^camera_from_target: expected a 4×4 matrix .* got shape \(3, 4\)$"):
        vservo.crlb(K, pose[:3], POINTS, 1.0)
    nan = pose.copy()
    nan[2, 3] = np.nan
    with pytest.raises(ValueError, match=r"^camera_from_target: expected finite numbers, got NaN$"):
        vservo.crlb(K, nan, POINTS, 1.0)
    with pytest.raises(TypeError):
        vservo.crlb(K, pose, POINTS, "1")


def test_a_pose_within_the_rotation_tolerance_is_taken():
    K = intrinsics()
    pose = nominal_pose(0.6, 5)
    pose[:3, :3] = rotation([0.1, 0.2, -0.3])
    nearly = pose.copy()
    nearly[:3, :3] *= 1 + 2e-7
    a = vservo.crlb(K, pose, POINTS, 1.0)
    b = vservo.crlb(K, nearly, POINTS, 1.0)
    assert b.translation_mm == pytest.approx(a.translation_mm, rel=1e-6)
