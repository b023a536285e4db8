"""vservo.estimate against `vservo estimate` on the same input, to the last digit: every
method, both cameras (one with fx ≠ fy and an off-centre principal point), refinement,
parameters, float32 input, and the failures' messages."""

import numpy as np
import pytest

import vservo
from conftest import CAMERAS, cli_estimate, scene


def assert_same(result, printed):
    """Every number the CLI printed, as the result's arrays hold it (exact equality)."""
    assert result.to_dict() == printed
    assert result.method == printed["method"]
    assert result.refine == printed.get("refine")
    assert result.R.shape == (3, 3) and result.R.dtype == np.float64
    assert result.R.tolist() == printed["rotation"]
    assert result.t.shape == (3,)
    assert result.t.tolist() == printed["translation"]
    assert result.rpy.tolist() == printed["rpy"]
    m = result.camera_from_target
    assert m.shape == (4, 4)
    assert m[:3, :3].tolist() == printed["rotation"]
    assert m[:3, 3].tolist() == printed["translation"]
    assert m[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    assert result.reprojection_rms_px == printed["reprojection_rms_px"]
    assert result.iterations == printed["iterations"]
    if "inliers" in printed:
        assert result.inliers.dtype == np.bool_
        assert result.inliers.tolist() == printed["inliers"]
    else:
        assert result.inliers is None
    if "alternative" in printed:
        a, p = result.alternative, printed["alternative"]
        assert a.R.tolist() == p["rotation"]
        assert a.t.tolist() == p["translation"]
        assert a.rpy.tolist() == p["rpy"]
        assert a.camera_from_target[:3, 3].tolist() == p["translation"]
        assert a.reprojection_rms_px == p["reprojection_rms_px"]
    else:
        assert result.alternative is None


def case(method, seed, K):
    """The input each method is for: a plane for IPPE, outliers for RANSAC."""
    points, pixels, _, _ = scene(seed, n=10, planar=(method == "ippe"), K=K)
    if method == "ransac":
        pixels = pixels.copy()
        pixels[[2, 7]] += [[45.0, -30.0], [-60.0, 25.0]]
    return points, pixels


@pytest.mark.parametrize("K", CAMERAS, ids=["paper-camera", "fx-fy-offcentre"])
@pytest.mark.parametrize("method", vservo.METHODS)
def test_every_method_matches_the_cli(tmp_path, method, K):
    for seed in (1, 2):
        points, pixels = case(method, seed, K)
        printed, error = cli_estimate(tmp_path, method, K, points, pixels)
        assert error is None, error
        assert_same(vservo.estimate(method, K, points, pixels), printed)


def test_the_methods_are_the_clis_one_shot_methods():
    assert vservo.METHODS == ["posit", "posit-centroid", "epnp", "epnp-gn", "sqpnp", "ippe", "ransac"]


def test_ransac_flags_the_outliers_and_ippe_gives_the_second_pose(tmp_path):
    K = CAMERAS[1]
    points, pixels = case("ransac", 3, K)
    r = vservo.estimate("ransac", K, points, pixels)
    assert r.inliers.tolist() == [i not in (2, 7) for i in range(10)]
    points, pixels = case("ippe", 3, K)
    r = vservo.estimate("ippe", K, points, pixels)
    assert r.alternative.reprojection_rms_px >= r.reprojection_rms_px


@pytest.mark.parametrize("method", ["posit", "epnp", "sqpnp", "ippe", "ransac"])
def test_refine_lm_matches_the_cli(tmp_path, method):
    K = CAMERAS[1]
    points, pixels = case(method, 4, K)
    printed, error = cli_estimate(tmp_path, method, K, points, pixels, refine="lm")
    assert error is None, error
    r = vservo.estimate(method, K, points, pixels, refine="lm")
    assert r.refine == "lm"
    assert_same(r, printed)
    plain = vservo.estimate(method, K, points, pixels, refine="none")
    if method != "ransac":  # RANSAC refines on its inliers by default
        assert plain.refine is None and plain.iterations < r.iterations


def test_params_are_a_scenarios_estimator_params(tmp_path):
    K = CAMERAS[0]
    points, pixels = case("ransac", 5, K)
    params = {
        "ransac": {"threshold_px": 2.5, "seed": 7, "final_estimator": "epnp", "refine": "none"},
        "posit": {"tolerance": 1e-3, "max_iterations": 50},
        "lm": {"max_iterations": 2},
    }
    for method, refine in [("ransac", None), ("posit", None), ("posit", "lm"), ("epnp-gn", None)]:
        printed, error = cli_estimate(tmp_path, method, K, points, pixels, refine=refine, params=params)
        assert error is None, error
        r = vservo.estimate(method, K, points, pixels, refine=refine, params=params)
        assert_same(r, printed)
    # the parameters change the answer (else the comparison above proves nothing about them)
    default = vservo.estimate("posit", K, points, pixels)
    assert vservo.estimate("posit", K, points, pixels, params=params).iterations != default.iterations


def test_a_camera_matrix_and_its_four_numbers_are_the_same_camera(tmp_path):
    fx, fy, cx, cy = K = CAMERAS[1]
    points, pixels = case("sqpnp", 6, K)
    matrix = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    a = vservo.estimate("sqpnp", matrix, points, pixels).to_dict()
    b = vservo.estimate("sqpnp", K, points, pixels).to_dict()
    printed, _ = cli_estimate(tmp_path, "sqpnp", K, points, pixels)
    assert a == b == printed
    # and fx, fy, cx, cy are read where they are (a swap would change the pose)
    swapped = vservo.estimate("sqpnp", (fy, fx, cx, cy), points, pixels).to_dict()
    assert swapped != a


def test_float32_input_is_the_same_numbers(tmp_path):
    K = CAMERAS[1]
    points, pixels = case("epnp", 7, K)
    # float32 numbers whose decimal texts are short (mm and 1/64 px steps), so that the
    # CLI reads them exactly (see conftest.short)
    p32 = (np.round(points * 1024) / 1024).astype(np.float32)
    m32 = (np.round(pixels * 64) / 64).astype(np.float32)
    assert p32.astype(np.float64).tolist() == (np.round(points * 1024) / 1024).tolist()
    printed, _ = cli_estimate(tmp_path, "epnp", K, p32, m32)
    assert_same(vservo.estimate("epnp", K, p32, m32), printed)
    assert vservo.estimate("epnp", K, p32.astype(np.float64), m32.astype(np.float64)).to_dict() == printed
    assert vservo.estimate("epnp", K, points, pixels).to_dict() != printed


def test_strided_and_fortran_arrays_read_the_same_numbers():
    K = CAMERAS[1]
    points, pixels = case("epnp", 8, K)
    expected = vservo.estimate("epnp", K, points, pixels).to_dict()
    wide = np.zeros((20, 6))
    wide[::2, 1:4] = points
    wide[::2, 4:6] = pixels
    assert vservo.estimate("epnp", K, wide[::2, 1:4], wide[::2, 4:6]).to_dict() == expected
    assert vservo.estimate("epnp", K, np.asfortranarray(points), np.asfortranarray(pixels)).to_dict() == expected
    reversed_rows = vservo.estimate("epnp", K, points[::-1][::-1], pixels[::-1][::-1]).to_dict()
    assert reversed_rows == expected
    assert vservo.estimate("epnp", K, points.tolist(), pixels.tolist()).to_dict() == expected


@pytest.mark.parametrize(
    "method,planar,n",
    [("posit", True, 8), ("ippe", False, 8), ("epnp", False, 3), ("ransac", False, 3)],
)
def test_a_failed_estimate_raises_with_the_clis_message(tmp_path, method, planar, n):
    K = CAMERAS[0]
    points, pixels, _, _ = scene(9, n=n, planar=planar, K=K)
    printed, message = cli_estimate(tmp_path, method, K, points, pixels)
    assert printed is None
    with pytest.raises(vservo.EstimateError) as raised:
        vservo.estimate(method, K, points, pixels)
    assert str(raised.value) == message
    assert isinstance(raised.value, ValueError)


def test_the_ekf_is_refused_with_the_clis_message(tmp_path):
    K = CAMERAS[0]
    points, pixels, _, _ = scene(10, K=K)
    _, message = cli_estimate(tmp_path, "ekf", K, points, pixels)
    with pytest.raises(ValueError) as raised:
        vservo.estimate("ekf", K, points, pixels)
    assert str(raised.value).startswith(message)
    assert "vservo.Ekf" in str(raised.value)
