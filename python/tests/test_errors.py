"""Bad input raises a Python exception with one line naming the argument: TypeError for
a wrong type, ValueError for a wrong shape or value. Never a crash, never a silent NaN."""

import math
import re

import numpy as np
import pytest

import vservo
from conftest import CAMERAS, cli_estimate, scene

K = CAMERAS[1]
POINTS, PIXELS, _, _ = scene(11, n=8, K=K)


def one_line(e):
    text = str(e.value)
    assert "\n" not in text and text
    return text


@pytest.mark.parametrize(
    "object_points,image_points,message",
    [
        (POINTS[:, :2], PIXELS, r"^object_points: expected an N×3 array, got shape \(8, 2\)$"),
        (POINTS, PIXELS[:, :1], r"^image_points: expected an N×2 array, got shape \(8, 1\)$"),
        (POINTS.ravel(), PIXELS, r"^object_points: expected an N×3 array, got shape \(24,\)$"),
        (POINTS[None], PIXELS, r"^object_points: expected an N×3 array, got shape \(1, 8, 3\)$"),
        (np.float64(1.0), PIXELS, r"^object_points: expected an N×3 array, got shape \(\)$"),
        (POINTS, PIXELS[:7], r"^object_points and image_points: 8 object points but 7 image points$"),
        (np.zeros((0, 3)), np.zeros((0, 2)), r"^epnp needs at least 4 correspondences, got 0$"),
    ],
)
def test_wrong_shapes_are_value_errors(object_points, image_points, message):
    with pytest.raises(ValueError, match=message) as e:
        vservo.estimate("epnp", K, object_points, image_points)
    one_line(e)


@pytest.mark.parametrize(
    "object_points,message",
    [
        (POINTS.astype(np.int64), r"^object_points: expected an N×3 array of float32 or float64, got an array of int64$"),
        (POINTS.astype(np.float16), r"got an array of float16$"),
        (POINTS.astype(np.complex128), r"got an array of complex128$"),
        (POINTS > 0, r"got an array of bool$"),
        (POINTS.astype(str), r"got an array of str"),
        ([["a", "b", "c"]] * 8, r"^object_points: expected an N×3 array of float32 or float64, got \[\['a'"),
        ([[1.0, 2.0, 3.0], [1.0, 2.0]], r"^object_points: expected an N×3 array of float32 or float64, got \[\[1.0"),
        (None, r"^object_points: expected an N×3 array of float32 or float64, got None$"),
        ({"x": 1}, r"^object_points: .* got \{'x': 1\}$"),
    ],
)
def test_wrong_types_are_type_errors(object_points, message):
    with pytest.raises(TypeError, match=message) as e:
        vservo.estimate("epnp", K, object_points, PIXELS)
    one_line(e)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("which", ["object_points", "image_points"])
def test_non_finite_numbers_are_value_errors(which, value):
    points, pixels = POINTS.copy(), PIXELS.copy()
    (points if which == "object_points" else pixels)[5, 1] = value
    with pytest.raises(ValueError, match=rf"^{which}\[5, 1\]: expected a finite number, got (NaN|inf|-inf)$"):
        vservo.estimate("sqpnp", K, points, pixels)
    with pytest.raises(ValueError, match=r"^frames\[0\]: "):
        vservo.estimate_batch("sqpnp", K, [(points, pixels)])


@pytest.mark.parametrize(
    "method,error,message",
    [
        ("epnpp", ValueError, r"^method: unknown method `epnpp`, expected one of posit, posit-centroid, epnp,"),
        ("", ValueError, r"^method: unknown method ``"),
        ("EPNP", ValueError, r"^method: unknown method `EPNP`"),
        (None, TypeError, r"^method: expected a string, got NoneType$"),
        (b"epnp", TypeError, r"^method: expected a string, got bytes$"),
    ],
)
def test_unknown_methods(method, error, message):
    with pytest.raises(error, match=message):
        vservo.estimate(method, K, POINTS, PIXELS)
    with pytest.raises(error, match=message):
        vservo.estimate_batch(method, K, [(POINTS, PIXELS)])


def test_unknown_refinement():
    with pytest.raises(ValueError, match=r"^refine: unknown refinement `gn`, expected lm or none$"):
        vservo.estimate("epnp", K, POINTS, PIXELS, refine="gn")
    with pytest.raises(TypeError, match=r"^refine: expected a string, got bool$"):
        vservo.estimate("epnp", K, POINTS, PIXELS, refine=True)


@pytest.mark.parametrize(
    "camera,error,message",
    [
        ((600, 600, 640), ValueError, r"^K: expected a 3×3 camera matrix or \(fx, fy, cx, cy\), got shape \(3,\)$"),
        (np.eye(4), ValueError, r"got shape \(4, 4\)$"),
        ([[600, 0.5, 640], [0, 600, 512], [0, 0, 1]], ValueError, r"^K: .* K\[0, 1\] \(the skew\) must be 0, got 0.5$"),
        ([[600, 0, 640], [0, 600, 512], [0, 0, 2]], ValueError, r"K\[2, 2\] must be 1, got 2$"),
        ([[600, 0, 640], [1, 600, 512], [0, 0, 1]], ValueError, r"K\[1, 0\] must be 0, got 1$"),
        ((0, 600, 640, 512), ValueError, r"^K: fx and fy must be positive, got fx = 0, fy = 600$"),
        ((600, -600, 640, 512), ValueError, r"^K: fx and fy must be positive, got fx = 600, fy = -600$"),
        ((600, 600, math.nan, 512), ValueError, r"^K: expected finite numbers, got NaN$"),
        (("600", 600, 640, 512), TypeError, r"^K: expected a 3×3 camera matrix or \(fx, fy, cx, cy\) of float32"),
        (None, TypeError, r"^K: "),
    ],
)
def test_bad_camera_matrices(camera, error, message):
    with pytest.raises(error, match=message) as e:
        vservo.estimate("epnp", camera, POINTS, PIXELS)
    one_line(e)


def test_integer_camera_numbers_are_fine():
    a = vservo.estimate("epnp", (600, 600, 640, 512), POINTS, PIXELS).to_dict()
    b = vservo.estimate("epnp", np.array([[600, 0, 640], [0, 600, 512], [0, 0, 1]]), POINTS, PIXELS).to_dict()
    assert a == b == vservo.estimate("epnp", (600.0, 600.0, 640.0, 512.0), POINTS, PIXELS).to_dict()


@pytest.mark.parametrize(
    "params,field",
    [
        ({"ransac": {"threshold_px": -1}}, "ransac.threshold_px"),
        ({"ransac": {"confidence": 1.0}}, "ransac.confidence"),
        ({"ransac": {"threshhold_px": 1}}, "ransac"),
        ({"sqpnp": {"refine": "gn"}}, "sqpnp.refine"),
        ({"posit": {"max_iterations": 0}}, "posit.max_iterations"),
        ({"lm": {"max_iterations": "20"}}, "lm.max_iterations"),
        ({"kalman": {}}, ""),
    ],
)
def test_bad_params_carry_the_clis_message(tmp_path, params, field):
    _, cli_message = cli_estimate(tmp_path, "ransac", K, POINTS, PIXELS, params=params)
    assert cli_message.startswith("estimator_params")
    with pytest.raises(ValueError) as e:
        vservo.estimate("ransac", K, POINTS, PIXELS, params=params)
    # the same line, the argument named `params` where the file has `estimator_params`, and
    # without the position in the file
    cli_message = re.sub(r" at line \d+ column \d+$", "", cli_message)
    assert one_line(e) == "params" + cli_message[len("estimator_params"):]
    assert one_line(e).startswith(f"params.{field}" if field else "params")


def test_params_of_the_wrong_type_or_not_json():
    with pytest.raises(TypeError, match=r"^params: expected a dict like a scenario's estimator_params, got list$"):
        vservo.estimate("epnp", K, POINTS, PIXELS, params=[1])
    with pytest.raises(TypeError, match=r"^params: Object of type ndarray is not JSON serializable$"):
        vservo.estimate("epnp", K, POINTS, PIXELS, params={"ransac": {"threshold_px": np.ones(1)}})
    with pytest.raises(ValueError, match=r"^params.ransac.threshold_px: expected a finite number, got NaN$"):
        vservo.estimate("epnp", K, POINTS, PIXELS, params={"ransac": {"threshold_px": float("nan")}})
    with pytest.raises(ValueError, match=r"^params.lm.tolerance: expected a finite number, got inf$"):
        vservo.estimate("epnp", K, POINTS, PIXELS, params={"lm": {"tolerance": float("inf")}})


def test_distortion_is_refused_until_the_core_models_it():
    with pytest.raises(ValueError, match=r"^distortion: distortion is not supported by this build \(pass None\)$"):
        vservo.estimate("epnp", K, POINTS, PIXELS, distortion=[0.1, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"^distortion: distortion is not supported by this build"):
        vservo.estimate_batch("epnp", K, [(POINTS, PIXELS)], distortion={"k1": 0.1})
    assert vservo.estimate("epnp", K, POINTS, PIXELS, distortion=None).to_dict()


@pytest.mark.parametrize("method", vservo.METHODS)
@pytest.mark.parametrize("scale", [1e-200, 1e150, 1e300])
def test_extreme_numbers_give_finite_poses_or_an_error(method, scale):
    """Tiny and huge coordinates: every number out is finite, or the estimator says why not."""
    planar = method == "ippe"
    points, pixels, _, _ = scene(12, n=10, planar=planar, K=K)
    for object_points, image_points in [(points * scale, pixels), (points, pixels * scale)]:
        try:
            r = vservo.estimate(method, K, object_points, image_points)
        except vservo.EstimateError as e:
            assert "\n" not in str(e)
            continue
        values = [*r.R.ravel(), *r.t, *r.rpy, r.reprojection_rms_px]
        assert all(math.isfinite(v) for v in values), (method, scale, values)


def test_points_behind_the_camera_or_coincident():
    with pytest.raises(vservo.EstimateError, match=r"^degenerate configuration: all object points coincide$"):
        vservo.estimate("epnp", K, np.zeros((6, 3)), PIXELS[:6])
    with pytest.raises(vservo.EstimateError):
        vservo.estimate("sqpnp", K, POINTS, np.full((8, 2), 300.0))


def test_python_lists_of_integers_are_numbers_but_integer_arrays_are_refused():
    pixels = np.round(PIXELS)
    as_lists = vservo.estimate("epnp", K, POINTS.tolist(), pixels.astype(int).tolist()).to_dict()
    assert as_lists == vservo.estimate("epnp", K, POINTS, pixels).to_dict()
    with pytest.raises(TypeError, match=r"^image_points: .* got an array of int64$"):
        vservo.estimate("epnp", K, POINTS, pixels.astype(np.int64))
    with pytest.raises(TypeError, match=r"^image_points: .* got \[\[True"):
        vservo.estimate("epnp", K, POINTS, (pixels > 0).tolist())
