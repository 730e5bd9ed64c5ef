"""The calibration engine: keypoints (+ lines, conics) -> a SoccerNet camera, or the reason there is none.

``calibrate()`` composes small strategy functions: the paper's ``opencv``, ``multiplane``, ``voter`` and
``iterative_voter`` (:mod:`.planar`, :mod:`.voter`), line intersections (:mod:`.lines`), sanity limits
(:mod:`.sanity`) and a joint robust refinement with radial distortion (:mod:`.refine`). All thresholds live in
:class:`SolverConfig`.
"""

from __future__ import annotations

from pitchcal.calibrate.config import ALGORITHMS, DISTORTIONS, SolverConfig, load_solver_config
from pitchcal.calibrate.core import calibrate, confidence_score
from pitchcal.calibrate.result import CalibrationResult, FailReason

__all__ = [
    "ALGORITHMS",
    "DISTORTIONS",
    "CalibrationResult",
    "FailReason",
    "SolverConfig",
    "calibrate",
    "confidence_score",
    "load_solver_config",
]
