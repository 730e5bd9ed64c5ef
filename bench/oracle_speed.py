"""CPU time of the oracle ``--lines`` calibration, this tree against an earlier revision, measured in one run.

    .venv/bin/python bench/oracle_speed.py [--baseline 985f052] [--rounds 2] [--limit N] [--noisy]
        [--markdown bench/results/oracle_speed.md]

The default ``--lines`` row of ``bench/oracle.py`` (the 400 sn22-dev annotations: derived keypoints, annotated
line and conic points, the default solver; ``--noisy``: the row with 2 px noise, 20 % dropout and 5 % outliers)
in a fresh process per run with the ``--baseline`` revision's ``src/`` (``git archive``) or this tree's, the two
taking turns for ``--rounds`` rounds. Prints the CPU time of ``calibrate()`` per frame (mean, median, p99; one
core), the Score (completeness x Acc@5) and whether the two trees give the same cameras, bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402

DEV = REPO.parent / "shared" / "data" / "sn22-dev" / "gt"


def _child(args: argparse.Namespace) -> int:
    """One pass over the annotations with ``--src`` first on the path; prints one JSON line."""
    sys.path.insert(0, str(args.src))
    import numpy as np

    from pitchcal.annotations import load_annotation
    from pitchcal.calibrate import SolverConfig
    try:
        from pitchcal.evaluate.oracle import Perturbation, calibrate_input, oracle_input
    except ImportError:  # a revision from before the module moved into evaluate/
        try:
            from pitchcal.oracle import Perturbation, calibrate_input, oracle_input  # type: ignore[no-redef]
        except ImportError:  # a revision from before the module left the solver package
            from pitchcal.calibrate.batch import Perturbation, calibrate_input, oracle_input  # type: ignore[no-redef]
    from pitchcal.evaluate import evaluate_camera

    files = sorted(args.gt.glob("*.json"))[: args.limit or None]
    pert = Perturbation(noise_px=2.0, dropout=0.2, outliers=0.05, seed=0) if args.noisy else Perturbation()
    cpu, acc, digest = [], [], hashlib.sha256()
    for f in files:
        ann = load_annotation(f)
        res, _, seconds = calibrate_input(oracle_input(f.stem, ann, (960, 540), True), SolverConfig(), pert)
        cpu.append(1e3 * seconds)
        cam = res.camera
        if cam is None:
            digest.update(f"{f.stem}:none".encode())
            continue
        digest.update(np.concatenate([[cam.fx], cam.rotation.ravel(), cam.position, cam.distortion]).tobytes())
        acc.append(float(evaluate_camera(cam, ann, (960, 540), (5.0,)).accuracy[0]))
    c = np.array(cpu)
    score = len(acc) / len(files) * float(np.mean(acc)) if acc else 0.0
    print(json.dumps({"frames": len(files), "mean": c.mean(), "median": float(np.median(c)),
                      "p99": float(np.percentile(c, 99)), "score": score, "cameras": digest.hexdigest()}))  # fmt: skip
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="985f052", help="git revision to compare against (its src/)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--limit", type=int, default=0, help="only the first N annotations")
    ap.add_argument("--noisy", action="store_true", help="the perturbed row (2 px, 20 %% dropout, 5 %% outliers)")
    ap.add_argument("--gt", type=Path, default=DEV)
    ap.add_argument("--markdown", type=Path, default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--src", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return _child(args)
    if not args.gt.is_dir():
        print(f"{args.gt} not found: the shared data set is needed", file=sys.stderr)
        return 1
    rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", args.baseline], check=True,
                         capture_output=True, text=True).stdout.strip()  # fmt: skip
    runs: dict[str, list[dict]] = {rev: [], "this tree": []}
    with tempfile.TemporaryDirectory(prefix="pitchcal-oracle-speed-") as tmp:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "src"], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        srcs = {rev: Path(tmp) / "src", "this tree": REPO / "src"}
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        for r in range(args.rounds):
            for label, src in srcs.items():
                cmd = [sys.executable, __file__, "--child", "--src", str(src), "--gt", str(args.gt),
                       "--limit", str(args.limit)] + (["--noisy"] if args.noisy else [])  # fmt: skip
                out = subprocess.run(cmd, env={**env, "PYTHONPATH": str(src)}, capture_output=True, text=True)
                if out.returncode != 0:
                    print(out.stderr[-3000:], file=sys.stderr)
                    return 1
                rec = json.loads(out.stdout.strip().splitlines()[-1])
                runs[label].append(rec)
                print(f"round {r + 1} {label}: mean {rec['mean']:.1f} ms", file=sys.stderr)
    best = {k: min(v, key=lambda x: x["mean"]) for k, v in runs.items()}
    row = "default --lines" + (", noise 2 px + dropout 0.2 + outliers 0.05" if args.noisy else "")
    lines = [
        f"# Oracle `--lines` CPU time, this tree against {rev} (`bench/oracle_speed.py`)",
        "",
        f"{best[rev]['frames']} sn22-dev annotations, the `{row}` row of `bench/oracle.py`, one core, "
        f"{args.rounds} interleaved rounds (the round with the lowest mean shown; each round's means beside it); "
        f"machine load average {os.getloadavg()[0]:.2f} after the runs.",
        "",
        "| code | CPU ms/frame mean | median | p99 | each round's mean | Score | cameras |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, rec in best.items():
        same = "(reference)" if label == rev else (
            "identical, bit for bit" if rec["cameras"] == best[rev]["cameras"] else "**differ**")  # fmt: skip
        each = ", ".join(f"{x['mean']:.1f}" for x in runs[label])
        lines.append(f"| {label} | {rec['mean']:.1f} | {rec['median']:.1f} | {rec['p99']:.1f} | {each} | "
                     f"{rec['score']:.4f} | {same} |")  # fmt: skip
    lines.append("")
    lines.append(f"Mean ratio: {best[rev]['mean'] / best['this tree']['mean']:.2f}x.")
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
