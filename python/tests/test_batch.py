"""vservo.estimate_batch: the same answer as vservo.estimate (and so as the CLI) on every
frame, in the order given, ragged frames, failed frames as None with the CLI's message."""

import numpy as np
import pytest

import vservo
from conftest import CAMERAS, cli_estimate, scene


def frames(count, seed=0):
    """Frames of 4 to 12 points (ragged); every fifth has 3 points (EPnP fails)."""
    out = []
    for i in range(count):
        n = 3 if i % 5 == 4 else 4 + (seed + i) % 9
        points, pixels, _, _ = scene(1000 * seed + i, n=n)
        out.append((points, pixels))
    return out


@pytest.mark.parametrize("method,refine", [("epnp", None), ("sqpnp", "lm"), ("ransac", None)])
def test_batch_is_estimate_on_every_frame_in_order(method, refine):
    K = CAMERAS[1]
    batch = frames(60, seed=1)
    results, errors = vservo.estimate_batch(method, K, batch, refine=refine)
    assert len(results) == len(batch)
    for i, (points, pixels) in enumerate(batch):
        try:
            expected = vservo.estimate(method, K, points, pixels, refine=refine).to_dict()
        except vservo.EstimateError as e:
            assert results[i] is None
            assert errors[i] == str(e)
            continue
        assert i not in errors
        assert results[i].to_dict() == expected
    if method != "sqpnp":  # SQPnP solves 3 points too
        assert sorted(errors) == [i for i in range(len(batch)) if i % 5 == 4]


def test_batch_matches_the_cli_frame_by_frame(tmp_path):
    K = CAMERAS[0]
    batch = frames(10, seed=2)
    results, errors = vservo.estimate_batch("epnp", K, batch)
    for i, (points, pixels) in enumerate(batch):
        printed, message = cli_estimate(tmp_path, "epnp", K, points, pixels)
        if printed is None:
            assert results[i] is None and errors[i] == message
        else:
            assert results[i].to_dict() == printed


def test_params_and_refine_reach_every_frame():
    K = CAMERAS[1]
    batch = frames(12, seed=3)
    params = {"ransac": {"threshold_px": 1.5, "seed": 3}}
    results, _ = vservo.estimate_batch("ransac", K, batch, params=params)
    for (points, pixels), r in zip(batch, results):
        if r is not None:
            assert r.to_dict() == vservo.estimate("ransac", K, points, pixels, params=params).to_dict()


def test_an_empty_batch_and_a_tuple_of_frames():
    assert vservo.estimate_batch("epnp", CAMERAS[0], []) == ([], {})
    batch = tuple(frames(3, seed=4))
    results, errors = vservo.estimate_batch("epnp", CAMERAS[0], batch)
    assert len(results) == 3 and errors == {}
    # each frame a tuple or a list of two
    as_lists = vservo.estimate_batch("epnp", CAMERAS[0], [list(f) for f in batch])[0]
    assert [r.to_dict() for r in as_lists] == [r.to_dict() for r in results]
    with pytest.raises(TypeError, match=r"^frames\[0\]: expected a pair \(object_points, image_points\), got tuple$"):
        vservo.estimate_batch("epnp", CAMERAS[0], [(*batch[0], batch[0][0])])


def test_a_frame_of_the_wrong_shape_or_type_raises_before_any_is_estimated():
    K = CAMERAS[0]
    good = frames(3, seed=5)
    with pytest.raises(ValueError, match=r"^frames\[1\]: image_points: expected an N×2 array, got shape \(8, 3\)$"):
        vservo.estimate_batch("epnp", K, [good[0], (good[1][0], np.zeros((8, 3))), good[2]])
    with pytest.raises(TypeError, match=r"^frames\[2\]: expected a pair \(object_points, image_points\)"):
        vservo.estimate_batch("epnp", K, [good[0], good[1], good[2][0]])
    with pytest.raises(TypeError, match=r"^frames\[0\]: object_points: .* got an array of int64$"):
        vservo.estimate_batch("epnp", K, [(good[0][0].astype(np.int64), good[0][1])])
    with pytest.raises(ValueError, match=r"^frames\[0\]: image_points\[3, 1\]: expected a finite number, got NaN$"):
        pixels = good[0][1].copy()
        pixels[3, 1] = np.nan
        vservo.estimate_batch("epnp", K, [(good[0][0], pixels)])
    with pytest.raises(TypeError, match=r"^frames: expected a list"):
        vservo.estimate_batch("epnp", K, 3)
    with pytest.raises(ValueError, match=r"^method: unknown method `pnp`"):
        vservo.estimate_batch("pnp", K, good)
