"""Shared helpers: the vservo command line (the reference every function is checked
against, to the last digit), and seeded test data."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def vservo_binary() -> Path:
    """The built CLI: ``$VSERVO_BIN``, or the repository's ``target/release/vservo``."""
    path = Path(os.environ.get("VSERVO_BIN", REPO / "target" / "release" / "vservo"))
    if not path.is_file():
        pytest.fail(
            f"{path} does not exist: build the command line first (cargo build --release), "
            "the tests compare the package with it"
        )
    return path


def run_cli(args, cwd=None):
    """Run ``vservo ARGS``; returns the completed process (stdout, stderr, returncode)."""
    return subprocess.run(
        [str(vservo_binary()), *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
    )


def cli_estimate(tmp_path, method, K, object_points, image_points, refine=None, params=None):
    """``vservo estimate`` on the same input: ``(output dict, None)`` or ``(None, message)``,
    the message being the error line without ``error: FILE: ``."""
    fx, fy, cx, cy = K
    doc = {
        "camera": {"fx": fx, "fy": fy, "cx": cx, "cy": cy},
        # float32 inputs reach the CLI as the same numbers, written as float64
        "object_points": np.asarray(object_points, dtype=np.float64).tolist(),
        "image_points": np.asarray(image_points, dtype=np.float64).tolist(),
    }
    if params is not None:
        doc["estimator_params"] = params
    path = tmp_path / f"input_{method}.json"
    # json writes repr(float): the shortest text that reads back to the same double
    path.write_text(json.dumps(doc))
    args = ["estimate", "--method", method, "--input", path]
    if refine is not None:
        args += ["--refine", refine]
    done = run_cli(args)
    if done.returncode == 0:
        return json.loads(done.stdout), None
    assert done.returncode == 2, done.stderr
    prefix = f"error: {path}: "
    line = done.stderr.strip()
    assert line.startswith(prefix), line
    return None, line[len(prefix):]


def rotation(axis_angle):
    """Rodrigues' formula: the rotation matrix of a θu vector."""
    w = np.asarray(axis_angle, dtype=np.float64)
    theta = np.linalg.norm(w)
    if theta == 0.0:
        return np.eye(3)
    k = w / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def cube(side=0.1):
    """vservo's cube (``Target::cube``): the corners in its order, z = −h face first."""
    h = side / 2.0
    return np.array(
        [[x, y, z] for z in (-h, h) for (x, y) in ((-h, -h), (-h, h), (h, h), (h, -h))],
        dtype=np.float64,
    )


def project(K, R, t, points):
    """Pixels of object points seen from ``camera_from_target = (R, t)``."""
    fx, fy, cx, cy = K
    pc = points @ R.T + t
    return np.column_stack([fx * pc[:, 0] / pc[:, 2] + cx, fy * pc[:, 1] / pc[:, 2] + cy])


#: Cameras the paper does not use: fx ≠ fy, the principal point off the image centre.
CAMERAS = [(600.0, 600.0, 640.0, 512.0), (820.0, 610.0, 300.5, 700.25)]


def scene(seed, n=8, planar=False, noise_px=0.5, K=CAMERAS[1]):
    """A seeded random scene: object points (a cloud, or a plane z = 0), a pose in front
    of the camera and the noisy pixels."""
    rng = np.random.default_rng(seed)
    if planar:
        points = np.column_stack([rng.uniform(-0.1, 0.1, (n, 2)), np.zeros(n)])
    else:
        points = rng.uniform(-0.1, 0.1, (n, 3))
    R = rotation(rng.uniform(-0.6, 0.6, 3))
    t = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.5, 1.2)])
    pixels = project(K, R, t, points) + rng.normal(0.0, noise_px, (n, 2))
    return short(points, 9), short(pixels, 6), R, t


def short(values, decimals):
    """The numbers rounded to a few decimals: the doubles nearest to short decimal texts.

    `vservo estimate` reads its JSON with serde_json, whose default float parser may miss
    the nearest double by one unit in the last place when a number has 16 or 17 significant
    digits (measured: 10 397 of 100 000 random doubles written with `{:?}` read back
    different); texts of up to 15 significant digits it reads exactly. With these inputs the
    CLI and the package get the same numbers, and their outputs can be compared exactly."""
    return np.round(np.asarray(values, dtype=np.float64), decimals)


#: A scenario's camera that is not the paper's: fx ≠ fy, the principal point off centre.
SCENARIO_CAMERA = {
    "focal_length": 0.006,
    "pixel_pitch": [1e-5, 1.2e-5],
    "resolution": [1280, 1024],
    "principal_point": [600.5, 480.25],
}

#: A target that is not the cube: seven points of a roughly box-shaped object.
IRREGULAR_POINTS = [
    [-0.06, -0.04, -0.03],
    [0.05, -0.05, -0.02],
    [0.06, 0.04, -0.04],
    [-0.05, 0.05, 0.0],
    [0.0, 0.0, 0.05],
    [0.04, -0.02, 0.06],
    [-0.03, 0.03, 0.04],
]


def intrinsics_of(camera):
    """`Camera::intrinsics`: fx = f/px, fy = f/py, the principal point."""
    fx = camera["focal_length"] / camera["pixel_pitch"][0]
    fy = camera["focal_length"] / camera["pixel_pitch"][1]
    return (fx, fy, *camera["principal_point"])
