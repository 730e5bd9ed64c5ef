"""How much of the keypoint-only Score lost under the detector simulation is the solver's fault?

On ../shared/data/sn22-dev (400 real annotations), keypoints only, ``--noise 2 --dropout 0.2 --outliers 0.05``
(the same draws as ``pitchcal calibrate-annotations``, seed 0). Rows:

1. clean: the default engine on the exact annotation-derived keypoints;
2. perturbed: the default engine on the perturbed keypoints (what the issue measures);
3. outliers removed: the perturbed keypoints with the moved points deleted (a perfect outlier rejector);
4. + clean start: (3), but the refinement starts from the clean run's camera (no search error at all);
5. + position prior: (4) plus a Gaussian prior of 2 m centred on the clean camera's position (an oracle prior
   no real detector has: the most any camera-position prior could add).

If (4) and (5) stay near (3), the loss is the information the noisy, thinned keypoints carry, not the solver.
Printed and written to ``bench/results/oracle_noise.md``.

    .venv/bin/python bench/oracle_noise_bound.py
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import pitchcal.calibrate.refine as refine_mod  # noqa: E402
from pitchcal.annotations import load_annotation  # noqa: E402
from pitchcal.calibrate import SolverConfig, calibrate  # noqa: E402
from pitchcal.calibrate.refine import refine_camera  # noqa: E402
from pitchcal.evaluate import evaluate_camera  # noqa: E402
from pitchcal.evaluate.oracle import Perturbation, oracle_input  # noqa: E402
from pitchcal.pitch import SOCCERNET_PITCH  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEV = ROOT.parent / "shared" / "data" / "sn22-dev" / "gt"
OUT = ROOT / "bench" / "results" / "oracle_noise.md"
WH = (960, 540)
PERTURBATION = Perturbation(noise_px=2.0, dropout=0.2, outliers=0.05, seed=0)
PRIOR_SIGMA_M = 2.0


def perturbed(fid: str, kp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The CLI's draws for this frame (see ``pitchcal.evaluate.oracle.perturb``): (perturbed, moved mask)."""
    rng = PERTURBATION.rng(fid)
    out = np.array(kp, dtype=np.float64)
    present = np.isfinite(out[:, 0])
    out[:, :2] += rng.normal(0.0, PERTURBATION.noise_px, (57, 2))
    drop = rng.random(57) < PERTURBATION.dropout
    move = (rng.random(57) < PERTURBATION.outliers) & present & ~drop
    out[move, 0] = rng.uniform(0, WH[0], int(move.sum()))
    out[move, 1] = rng.uniform(0, WH[1], int(move.sum()))
    out[drop] = np.nan
    return out, move


class PositionPrior:
    """Adds ``(C - centre) / sigma`` to the refinement's residuals while active (bench-only instrumentation)."""

    def __init__(self) -> None:
        self.centre: np.ndarray | None = None
        self._orig = refine_mod._Problem.residuals_batch
        prior = self

        def residuals_batch(problem, xb, windows=None):  # type: ignore[no-untyped-def]
            r, near = prior._orig(problem, xb, windows)
            if prior.centre is not None:
                r = np.concatenate([r, (xb[:, 4:7] - prior.centre) / PRIOR_SIGMA_M], axis=1)
            return r, near

        refine_mod._Problem.residuals_batch = residuals_batch  # type: ignore[method-assign]


def main() -> int:
    if not DEV.is_dir():
        print(f"needs {DEV}", file=sys.stderr)
        return 1
    cfg = SolverConfig()
    prior = PositionPrior()
    acc: dict[str, list[float | None]] = {k: [] for k in ("clean", "perturbed", "no_outliers", "start", "prior")}

    def score(camera: object, ann: dict) -> float | None:
        if camera is None:
            return None
        return float(evaluate_camera(camera, ann, WH, (5.0,)).accuracy[0])  # type: ignore[arg-type]

    for path in sorted(DEV.glob("*.json")):
        ann = load_annotation(path)
        kp = oracle_input(path.stem, ann, WH, False).keypoints
        clean = calibrate(kp, None, None, WH, cfg)
        noisy, moved = perturbed(path.stem, kp)
        acc["clean"].append(score(clean.camera, ann))
        acc["perturbed"].append(score(calibrate(noisy, None, None, WH, cfg).camera, ann))
        noisy[moved] = np.nan
        r = calibrate(noisy, None, None, WH, cfg)
        acc["no_outliers"].append(score(r.camera, ann))
        if clean.camera is None or r.camera is None:
            acc["start"].append(score(r.camera, ann))
            acc["prior"].append(score(r.camera, ann))
            continue
        ok = np.isfinite(noisy[:, 0])
        world, pix, conf = SOCCERNET_PITCH.keypoints[ok], noisy[ok, :2], noisy[ok, 2]
        acc["start"].append(score(refine_camera(clean.camera, world, pix, {}, WH, cfg, conf).camera, ann))
        prior.centre = clean.camera.position
        acc["prior"].append(score(refine_camera(clean.camera, world, pix, {}, WH, cfg, conf).camera, ann))
        prior.centre = None
    names = {
        "clean": "clean keypoints (default)",
        "perturbed": "perturbed (noise 2 px, dropout 0.2, outliers 0.05)",
        "no_outliers": "perturbed, outliers removed (perfect rejection)",
        "start": "... + refined from the clean camera",
        "prior": f"... + oracle position prior ({PRIOR_SIGMA_M:g} m)",
    }
    lines = [
        "",
        "## Keypoints-only loss under the detector simulation: solver or information?",
        "",
        "`.venv/bin/python bench/oracle_noise_bound.py` (400 frames, keypoints only, seed 0)",
        "",
        "| input | Acc@5 | completeness | Score |",
        "|---|---|---|---|",
    ]
    for key, label in names.items():
        found = [a for a in acc[key] if a is not None]
        comp = len(found) / len(acc[key])
        lines.append(f"| {label} | {np.mean(found):.4f} | {comp:.4f} | {comp * np.mean(found):.4f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    OUT.write_text(text.lstrip("\n").replace("## ", "# ", 1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
