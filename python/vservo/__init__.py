"""vservo from Python: pose estimators, the EKF and the Cramér–Rao bound on numpy arrays.

Every function is vservo's simulation core (Rust) called directly: the same code as the
command line `vservo estimate`, to the last digit. Errors are Python exceptions carrying
vservo's one-line message: ``TypeError`` for a value of the wrong type, ``ValueError`` for
a wrong shape or value, :class:`EstimateError` (a ``ValueError``) when an estimator finds
no pose. See the guide's page "From Python" (``docs/python.md``).
"""

from ._vservo import (
    METHODS as METHODS,
    AlternativePose as AlternativePose,
    Ekf as Ekf,
    EstimateError as EstimateError,
    PoseBound as PoseBound,
    PoseEstimate as PoseEstimate,
    __version__ as __version__,
    crlb as crlb,
    estimate as estimate,
    estimate_batch as estimate_batch,
)

__all__ = [
    "METHODS",
    "AlternativePose",
    "Ekf",
    "EstimateError",
    "PoseBound",
    "PoseEstimate",
    "crlb",
    "estimate",
    "estimate_batch",
]
