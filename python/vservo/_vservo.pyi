"""Types of vservo's extension module (re-exported by ``vservo``)."""

from typing import Any, Dict, List, Literal, Mapping, Optional, Sequence, Tuple, Union, final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = [
    "estimate",
    "estimate_batch",
    "crlb",
    "Ekf",
    "PoseEstimate",
    "AlternativePose",
    "PoseBound",
    "EstimateError",
    "METHODS",
    "__version__",
]

#: The methods :func:`estimate` takes: ``posit``, ``posit-centroid``, ``epnp``,
#: ``epnp-gn``, ``sqpnp``, ``ippe``, ``ransac`` (the EKF is :class:`Ekf`).
METHODS: List[str]

_Method = Literal["posit", "posit-centroid", "epnp", "epnp-gn", "sqpnp", "ippe", "ransac"]
_Refine = Optional[Literal["lm", "none"]]

#: A 3×3 camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` or ``(fx, fy, cx, cy)``,
#: in pixels.
_CameraMatrix = Union[npt.ArrayLike, Sequence[float]]

#: An ``N×3`` (object points, metres) or ``N×2`` (pixels) array of float32 or float64,
#: or nested lists of floats.
_Points = Union[npt.NDArray[np.float64], npt.NDArray[np.float32], Sequence[Sequence[float]]]

#: A dict shaped like a scenario's ``estimator_params``, e.g.
#: ``{"ransac": {"threshold_px": 3}, "lm": {"max_iterations": 20}}``.
_EstimatorParams = Mapping[str, Any]

class EstimateError(ValueError):
    """An estimator found no pose (too few points, a degenerate configuration, no solution
    in front of the camera…); the message is vservo's."""

@final
class AlternativePose:
    """The other solution of an ambiguous problem: IPPE's second planar pose."""

    @property
    def R(self) -> npt.NDArray[np.float64]:
        """The rotation (3×3)."""
    @property
    def t(self) -> npt.NDArray[np.float64]:
        """The translation (3,), metres."""
    @property
    def camera_from_target(self) -> npt.NDArray[np.float64]:
        """``[[R, t], [0, 0, 0, 1]]`` (4×4)."""
    @property
    def rpy(self) -> npt.NDArray[np.float64]:
        """``[roll, pitch, yaw]`` (rad), ``R = Rz(roll)·Ry(pitch)·Rx(yaw)``."""
    @property
    def reprojection_rms_px(self) -> Optional[float]:
        """Its RMS reprojection error (pixels)."""

@final
class PoseEstimate:
    """The pose of the object in the camera frame, ``camera_from_target``:
    ``P_c = R·P_o + t``. Each array property returns a new array."""

    @property
    def method(self) -> str:
        """The method that made the estimate."""
    @property
    def refine(self) -> Optional[str]:
        """``"lm"`` when a Levenberg–Marquardt refinement followed the method."""
    @property
    def R(self) -> npt.NDArray[np.float64]:
        """The rotation (3×3)."""
    @property
    def t(self) -> npt.NDArray[np.float64]:
        """The translation (3,), metres."""
    @property
    def camera_from_target(self) -> npt.NDArray[np.float64]:
        """``[[R, t], [0, 0, 0, 1]]`` (4×4)."""
    @property
    def rpy(self) -> npt.NDArray[np.float64]:
        """``[roll, pitch, yaw]`` (rad), ``R = Rz(roll)·Ry(pitch)·Rx(yaw)`` (the paper's eq. 1)."""
    @property
    def reprojection_rms_px(self) -> Optional[float]:
        """The RMS reprojection error (pixels; RANSAC: over its inliers); ``None`` when the
        EKF predicted without a measurement."""
    @property
    def iterations(self) -> int:
        """The iterations the method used."""
    @property
    def inliers(self) -> Optional[npt.NDArray[np.bool_]]:
        """One flag per correspondence, ``True`` for an inlier (RANSAC only)."""
    @property
    def alternative(self) -> Optional[AlternativePose]:
        """The second planar pose (IPPE only)."""
    def to_dict(self) -> Dict[str, Any]:
        """The estimate as ``vservo estimate`` prints it (its JSON object)."""

@final
class PoseBound:
    """The Cramér–Rao bound of a pose at one noise level."""

    @property
    def translation_mm(self) -> float:
        """The smallest possible RMS translation error (mm)."""
    @property
    def rotation_deg(self) -> float:
        """The smallest possible RMS rotation angle (degrees)."""
    @property
    def covariance(self) -> npt.NDArray[np.float64]:
        """The bound on the covariance of ``[δt, δθ]`` (6×6; m², m·rad, rad²), ``δθ`` a θu
        vector in the camera frame."""
    @property
    def sigma_px(self) -> float:
        """The pixel noise σ the bound is for (px)."""
    @property
    def features(self) -> int:
        """The number of points that entered the bound."""

def estimate(
    method: _Method,
    K: _CameraMatrix,
    object_points: _Points,
    image_points: _Points,
    distortion: None = None,
    refine: _Refine = None,
    params: Optional[_EstimatorParams] = None,
) -> PoseEstimate:
    """The pose of an object from its points (``N×3``, object frame, metres) and their
    pixels (``N×2``), by one of :data:`METHODS`, as ``vservo estimate`` computes it.

    ``refine="lm"`` refines by Levenberg–Marquardt on the reprojection error; ``params``
    is a scenario's ``estimator_params``. ``distortion`` must be ``None`` in this build.

    Raises ``TypeError`` (wrong type), ``ValueError`` (wrong shape or value: NaN, an
    unknown method, a skewed ``K``) or :class:`EstimateError` (no pose)."""

def estimate_batch(
    method: _Method,
    K: _CameraMatrix,
    frames: Sequence[Tuple[_Points, _Points]],
    distortion: None = None,
    refine: _Refine = None,
    params: Optional[_EstimatorParams] = None,
) -> Tuple[List[Optional[PoseEstimate]], Dict[int, str]]:
    """:func:`estimate` on many frames ``(object_points, image_points)`` (their point
    counts may differ), in parallel on every core, without the GIL.

    Returns the estimates, ``None`` for a frame that failed, and the failures' messages
    by frame index. A frame of the wrong type or shape raises before any is estimated."""

def crlb(
    K: _CameraMatrix,
    camera_from_target: npt.ArrayLike,
    object_points: _Points,
    sigma_px: float,
) -> PoseBound:
    """The Cramér–Rao bound of the pose ``camera_from_target`` (4×4) estimated from every
    object point (``N×3``) seen with Gaussian pixel noise of ``sigma_px`` on each
    coordinate. Raises ``ValueError`` when the points do not determine the pose or one is
    behind the camera."""

@final
class Ekf:
    """The paper's 12-state extended Kalman filter over a fixed set of object points, one
    :meth:`update` per camera frame ``period`` seconds apart. ``r`` (px²) and ``q`` set
    the measurement and process noise variances (the paper's 1000 and 0.01); ``params``
    is a scenario's ``estimator_params`` (its ``ekf`` section is used)."""

    def __new__(
        cls,
        K: _CameraMatrix,
        object_points: _Points,
        period: float,
        r: Optional[float] = None,
        q: Optional[float] = None,
        params: Optional[_EstimatorParams] = None,
    ) -> "Ekf": ...
    def update(
        self,
        image_points: _Points,
        twist: Optional[npt.ArrayLike] = None,
        ids: Optional[Sequence[int]] = None,
    ) -> PoseEstimate:
        """Predict, then correct with the image points (``N×2``, one per object point,
        or one per index of ``ids`` when only some are seen; none: predict only).
        ``twist`` is the camera's own motion since the previous frame, ``[v, ω]`` (6,) in
        the camera frame (m/s, rad/s), the control input of the prediction. The first
        update initialises the filter (EPnP, or ``params["ekf"]["init"]``)."""
    def reset(self) -> None:
        """Forget the state: the next update initialises again."""
    @property
    def initialised(self) -> bool: ...
    @property
    def period(self) -> float: ...
    @property
    def r(self) -> float: ...
    @property
    def q(self) -> float: ...
