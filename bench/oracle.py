"""Oracle ablation of the calibration engine on ../shared/data/sn22-dev (400 real annotations).

Each row feeds the annotation-derived keypoints (confidence 1; with "lines" also the annotated line and conic
points) to ``pitchcal.calibrate`` under one configuration and scores the cameras with the SoccerNet metric
(``pitchcal.evaluate``). Columns: Acc@5, Acc@10, completeness, Score = completeness x Acc@5, and the
calibration's CPU time per frame (median, p99; one process, one core). Printed and written to
``bench/results/oracle.md``.

    .venv/bin/python bench/oracle.py [--limit N] [--rows substring] [--rounding N]

``--rounding N`` also runs each row N more times with the derived keypoints moved by at most 1e-9 px (seeded
uniform draws: far below any annotation's precision, at the level where float rounding already differs between
CPUs and between two orders of the same arithmetic) and gives the range of the Score over the N + 1 runs: how
many of a row's digits are the engine's and how many are rounding (the noisy rows are chaotic there).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from pitchcal.annotations import load_annotation  # noqa: E402
from pitchcal.calibrate import SolverConfig  # noqa: E402
from pitchcal.evaluate.oracle import FrameInput, Perturbation, calibrate_input, oracle_input  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEV = ROOT.parent / "shared" / "data" / "sn22-dev" / "gt"
OUT = ROOT / "bench" / "results" / "oracle.md"
WH = (960, 540)


def accuracy(camera: object, annotation: dict) -> tuple[float, float]:
    """Acc@5, Acc@10 of one camera (the project's evaluator)."""
    from pitchcal.evaluate import evaluate_camera

    r = evaluate_camera(camera, annotation, WH, thresholds=(5, 10))  # type: ignore[arg-type]
    return float(r.accuracy[0]), float(r.accuracy[1])


@dataclass(frozen=True)
class Row:
    name: str
    config: SolverConfig
    lines: bool = False
    perturbation: Perturbation = field(default_factory=Perturbation)


def rows() -> list[Row]:
    base = SolverConfig()
    paper = SolverConfig(refine=False, distortion="none")
    noisy = Perturbation(noise_px=2.0, dropout=0.2, outliers=0.05, seed=0)
    out = [Row(f"{a}, no refine (paper)", SolverConfig(algorithm=a, refine=False, distortion="none"))
           for a in ("opencv", "multiplane", "voter", "iterative_voter")]  # fmt: skip
    out += [Row(f"{a} + refine k1", SolverConfig(algorithm=a)) for a in ("opencv", "multiplane", "voter")]
    out += [
        Row("iterative_voter + refine, no distortion", SolverConfig(distortion="none")),
        Row("iterative_voter + refine k1 (default)", base),
        Row("iterative_voter + refine k1k2", SolverConfig(distortion="k1k2")),
        Row("+lines, no refine", paper, lines=True),
        Row("+lines, refine, no distortion", SolverConfig(distortion="none"), lines=True),
        Row("+lines, refine k1 (default --lines)", base, lines=True),
        Row("+lines, refine k1k2", SolverConfig(distortion="k1k2"), lines=True),
        Row("Table 1: intersections only (paper cfg)", paper.with_overrides({"keypoint_groups": ("line-line",)})),
        Row("Table 1: + tangent points (paper cfg)",
            paper.with_overrides({"keypoint_groups": ("line-line", "line-conic", "tangent")})),
        Row("Table 1: + extra points (paper cfg)", paper),
        Row("Table 1: intersections only, refine k1", base.with_overrides({"keypoint_groups": ("line-line",)})),
        Row("Table 1: + tangent points, refine k1",
            base.with_overrides({"keypoint_groups": ("line-line", "line-conic", "tangent")})),
        Row("default, noise 2 px + dropout 0.2 + outliers 0.05", base, perturbation=noisy),
        Row("default --lines, noise 2 px + dropout 0.2 + outliers 0.05", base, lines=True, perturbation=noisy),
    ]  # fmt: skip
    return out


@dataclass
class RowResult:
    acc5: float
    acc10: float
    completeness: float
    score: float
    ms_median: float
    ms_p99: float
    ms_mean: float
    failures: dict[str, int]
    confidences: list[tuple[float, float]]  # (confidence, acc@5) per found frame


def run_row(row: Row, frames: list[tuple[dict, FrameInput, FrameInput]]) -> RowResult:
    acc5, acc10, cpu, conf = [], [], [], []
    failures: dict[str, int] = {}
    for annotation, kp_only, with_lines in frames:
        inp = with_lines if row.lines else kp_only
        result, _, cpu_s = calibrate_input(inp, row.config, row.perturbation)
        cpu.append(1e3 * cpu_s)
        if result.camera is None:
            key = result.reason.value if result.reason else "?"
            failures[key] = failures.get(key, 0) + 1
            continue
        a5, a10 = accuracy(result.camera, annotation)
        acc5.append(a5)
        acc10.append(a10)
        conf.append((result.confidence, a5))
    n = len(frames)
    comp = len(acc5) / n
    m5 = float(np.mean(acc5)) if acc5 else 0.0
    return RowResult(
        m5, float(np.mean(acc10)) if acc10 else 0.0, comp, comp * m5, float(np.median(cpu)),
        float(np.percentile(cpu, 99)), float(np.mean(cpu)), failures, conf,
    )  # fmt: skip


ROUNDING_PX = 1e-9


def jittered(frames: list[tuple[dict, FrameInput, FrameInput]], seed: int) -> list[tuple[dict, FrameInput, FrameInput]]:
    """The frames with every derived keypoint moved by a seeded uniform draw of at most ``ROUNDING_PX``."""
    rng = np.random.default_rng(seed)
    out = []
    for annotation, kp_only, with_lines in frames:
        kp = with_lines.keypoints.copy()
        kp[:, :2] += rng.uniform(-ROUNDING_PX, ROUNDING_PX, (len(kp), 2))
        out.append((annotation, replace(kp_only, keypoints=kp), replace(with_lines, keypoints=kp)))
    return out


def reliability(conf: list[tuple[float, float]]) -> list[str]:
    """Mean Acc@5 per confidence bin: does the confidence rank frames?"""
    if not conf:
        return []
    c = np.array(conf)
    lines = ["| confidence | frames | mean Acc@5 |", "|---|---|---|"]
    edges = [0.0, 0.2, 0.4, 0.6, 0.8, 0.9, 1.01]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (c[:, 0] >= lo) & (c[:, 0] < hi)
        if sel.any():
            lines.append(f"| [{lo:.1f}, {min(hi, 1.0):.1f}) | {int(sel.sum())} | {c[sel, 1].mean():.3f} |")
    rho = float(np.corrcoef(np.argsort(np.argsort(c[:, 0])), np.argsort(np.argsort(c[:, 1])))[0, 1])
    lines.append(f"\nSpearman rank correlation of confidence and per-frame Acc@5: {rho:.3f}")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--limit", type=int, default=0, help="Only the first N annotations.")
    ap.add_argument("--rows", default="", help="Only rows whose name contains this text.")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--gt", type=Path, default=DEV, help="Folder of <id>.json annotations.")
    ap.add_argument("--rounding", type=int, default=0, help="Also N runs with the keypoints moved by <= 1e-9 px.")
    args = ap.parse_args()
    if not args.gt.is_dir():
        print(f"{args.gt} not found: the shared data set is needed", file=sys.stderr)
        return 1
    files = sorted(args.gt.glob("*.json"))
    if args.limit:
        files = files[: args.limit]
    t = time.perf_counter()
    frames = []
    for p in files:
        ann = load_annotation(p)
        with_lines = oracle_input(p.stem, ann, WH, True)
        frames.append((ann, replace(with_lines, lines={}, conics={}), with_lines))
    print(f"derived {len(frames)} frames in {time.perf_counter() - t:.1f} s", file=sys.stderr)
    header = ["| configuration | Acc@5 | Acc@10 | completeness | Score | CPU ms/frame median | p99 | mean | not found |",
              "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    draws = [jittered(frames, seed) for seed in range(1, args.rounding + 1)]
    if draws:
        header = [header[0] + f" Score, keypoints moved <= {ROUNDING_PX:g} px ({len(draws)} draws + this) |",
                  header[1] + "---|"]  # fmt: skip
    table = list(header)
    print("\n".join(header), flush=True)
    default_conf: list[tuple[float, float]] = []
    for row in rows():
        if args.rows and args.rows not in row.name:
            continue
        r = run_row(row, frames)
        fails = ", ".join(f"{k} {v}" for k, v in sorted(r.failures.items())) or "-"
        line = (f"| {row.name} | {r.acc5:.4f} | {r.acc10:.4f} | {r.completeness:.4f} | {r.score:.4f} | "
                f"{r.ms_median:.1f} | {r.ms_p99:.1f} | {r.ms_mean:.1f} | {fails} |")  # fmt: skip
        if draws:
            scores = [r.score] + [run_row(row, d).score for d in draws]
            line += f" {min(scores):.4f} - {max(scores):.4f} |"
        print(line, flush=True)
        table.append(line)
        if row.name.startswith("+lines, refine k1 (default"):
            default_conf = r.confidences
    text = [
        "# Oracle ablation on sn22-dev",
        "",
        f"{len(frames)} annotations of `../shared/data/sn22-dev/gt`, keypoints from `pitchcal.annotations.derive`"
        " (confidence 1); '+lines' also feeds the annotated line and conic points. Score = completeness x Acc@5"
        " (`pitchcal.evaluate`). Times: CPU time of `calibrate()` per frame in one process (one core), on a"
        " machine shared with other jobs. Reference (Sportlight's own code, same keypoints): Acc@5 0.584,"
        " completeness 0.968, Score 0.565.",
        "",
        *table,
        "",
        "## Confidence of the default --lines row",
        "",
        *reliability(default_conf),
        "",
        "Produced by `.venv/bin/python bench/oracle.py"
        + (f" --rounding {args.rounding}" if args.rounding else "") + (f" --rows '{args.rows}'" if args.rows else "")
        + "`.",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(text) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
