"""End-to-end CPU frames/s of ``pitchcal calibrate``, this tree against an earlier revision, measured in one run.

    .venv/bin/python bench/cpu_speed.py [--baseline 985f052] [--frames 24] [--batch 4] [--rounds 2] [--threads 2]
        [--markdown bench/results/cpu.md]

Writes ``--frames`` synthetic 960x540 frames (seed 990001, PNG; not timed) and runs
:func:`pitchcal.cli.inference_cmd.run_calibrate` (what ``pitchcal calibrate DIR --out OUT`` runs: decoding, the
default model with the flip test, calibration and the marking-pixel refinement, the files written) in a fresh
process per run, with the ``--baseline`` revision's ``src/`` (checked out with ``git archive``) or this tree's, on
each backend, and this tree with ``--workers 2``. The configurations take turns round after round, so a change of
the machine's load hits all of them; each process warms up (model load, ONNX export into its own cache) on one
frame before the timed run. Prints frames/s (median of the rounds), the ratio to the baseline's default and to its
faster backend, the stages' own times per frame, the Score of the cameras against the frames' exact ground truth
(completeness x Acc@5, 960x540) and how far each camera is from the baseline torch run's (the largest pixel
distance between the two cameras' images of the pitch's keypoints in the frame, over all frames), and the ratio of
this tree's default to the baseline's default round by round. A baseline from before the ONNX backend (or
``--workers``) runs once per round, on torch, its only path (e.g. ``--baseline 2a77e8d``, the code issue 16 measured).
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402


def _child(args: argparse.Namespace) -> int:
    """One timed run in this process, with ``--src`` first on the path; prints one JSON line."""
    sys.path.insert(0, str(args.src))
    import numpy as np
    import torch

    from pitchcal.cli.inference_cmd import collect_inputs, run_calibrate
    from pitchcal.inference import Calibrator

    torch.set_num_threads(args.threads)
    items = collect_inputs([args.frames_dir])
    # a revision from before the ONNX backend or --workers has neither parameter: its only path (torch, 1 worker)
    cal_kw = {"backend": args.backend} if "backend" in inspect.signature(Calibrator).parameters else {}
    run_kw = {"workers": args.workers} if "workers" in inspect.signature(run_calibrate).parameters else {}
    cal = Calibrator(**cal_kw)
    cal.calibrate_batch([next(iter(items.values()))])  # warm-up: load, export, first-call allocations
    t0 = time.perf_counter()
    summary = run_calibrate(items, args.out, cal, batch=args.batch, quiet=True, **run_kw)
    wall = time.perf_counter() - t0
    timings = [json.loads(x)["timings"] for x in (args.out / "results.jsonl").read_text().splitlines()]
    stage = {k: 1000 * float(np.mean([t.get(k, 0.0) for t in timings])) for k in ("model", "calibrate", "refine_image")}
    backend = getattr(cal, "backend", "torch")
    print(json.dumps({"frames": summary["processed_now"], "seconds": wall, "backend": backend, "stages": stage}))
    return 0


def _cameras(out: Path) -> dict[str, object]:
    from pitchcal.camera import Camera

    return {p.stem.removeprefix("camera_"): Camera.from_json(p) for p in sorted(out.glob("camera_*.json"))}


def _max_camera_gap(a: dict[str, object], b: dict[str, object]) -> float:
    """The largest pixel distance between two runs' images of the pitch keypoints inside the 960x540 frame (inf:
    a frame has a camera in one run only)."""
    import numpy as np

    from pitchcal.pitch import SOCCERNET_PITCH

    if set(a) != set(b):
        return float("inf")
    world = SOCCERNET_PITCH.keypoints
    gap = 0.0
    for k, cam in a.items():
        (pa, fa), (pb, fb) = cam.project(world), b[k].project(world)  # type: ignore[attr-defined]
        inside = (pa >= 0).all(axis=1) & (pa[:, 0] <= 959) & (pa[:, 1] <= 539)
        ok = fa & fb & inside
        if ok.any():
            gap = max(gap, float(np.linalg.norm(pa[ok] - pb[ok], axis=1).max()))
    return gap


def _score(cams: dict[str, object], frames: list[object]) -> float:
    import numpy as np

    from pitchcal.evaluate import evaluate_camera

    acc = [
        float(evaluate_camera(cams[f"{i:05d}"], f.annotation, (960, 540), (5.0,)).accuracy[0])  # type: ignore[attr-defined]
        for i, f in enumerate(frames)
        if f"{i:05d}" in cams
    ]
    return len(acc) / len(frames) * float(np.mean(acc)) if acc else 0.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="985f052", help="git revision to compare against (its src/)")
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2, help="torch / ONNX Runtime threads of each run")
    ap.add_argument("--markdown", type=Path, default=None)
    ap.add_argument("--same-weights", action="store_true",
                    help="the baseline runs this tree's embedded model (a revision's own may be an older one)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--src", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--backend", default="auto", help=argparse.SUPPRESS)
    ap.add_argument("--workers", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--frames-dir", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return _child(args)

    import cv2
    import numpy as np

    from pitchcal.synth import render_frame

    rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", args.baseline], check=True,
                         capture_output=True, text=True).stdout.strip()  # fmt: skip
    tmp = Path(tempfile.mkdtemp(prefix="pitchcal-cpu-speed-"))
    base_src = tmp / "baseline"
    base_src.mkdir()
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "src"], check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(base_src)], input=archive.stdout, check=True)
    if args.same_weights:
        data = Path("src") / "pitchcal" / "data" / "default_keypoints.safetensors"
        shutil.copyfile(REPO / data, base_src / data)
    frames = [render_frame(990001, i) for i in range(args.frames)]
    frames_dir = tmp / "frames"
    frames_dir.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(frames_dir / f"{i:05d}.png"), f.image)
    baselines = [  # label, src, backend, workers; the last is the baseline's default
        (f"{rev}, torch", base_src / "src", "torch", 1),
        (f"{rev}, default (`--backend auto`)", base_src / "src", "auto", 1),
    ]
    if not (base_src / "src" / "pitchcal" / "models" / "onnx_backend.py").exists():  # torch was its only path
        baselines = [(f"{rev}, default (torch, its only backend)", base_src / "src", "torch", 1)]
    configs = baselines + [
        ("this tree, torch", REPO / "src", "torch", 1),
        ("this tree, default (`--backend auto`)", REPO / "src", "auto", 1),
        ("this tree, default, `--workers 2`", REPO / "src", "auto", 2),
    ]
    load = os.getloadavg()
    runs: dict[str, list[dict]] = {c[0]: [] for c in configs}
    for r in range(args.rounds):
        for label, src, backend, workers in configs:
            out = tmp / f"out{configs.index((label, src, backend, workers))}_{r}"
            env = {**os.environ, "XDG_CACHE_HOME": str(tmp / f"cache-{src.parent.name}"), "PYTHONPATH": str(src)}
            cmd = [sys.executable, __file__, "--child", "--src", str(src), "--backend", backend, "--workers",
                   str(workers), "--frames-dir", str(frames_dir), "--out", str(out), "--batch", str(args.batch),
                   "--threads", str(args.threads)]  # fmt: skip
            res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
            if res.returncode != 0:
                print(res.stderr[-3000:], file=sys.stderr)
                return 1
            rec = json.loads(res.stdout.strip().splitlines()[-1])
            rec["out"] = out
            runs[label].append(rec)
            print(f"round {r + 1} {label}: {rec['frames'] / rec['seconds']:.2f} frames/s", file=sys.stderr)
    reference = _cameras(runs[configs[0][0]][0]["out"])

    def fps(label: str) -> float:
        return float(np.median([x["frames"] / x["seconds"] for x in runs[label]]))

    base_label = baselines[-1][0]
    base_default, base_best = fps(base_label), max(fps(c[0]) for c in baselines)
    lines = [
        f"# End-to-end CPU frames/s, this tree against {rev} (`bench/cpu_speed.py`)",
        "",
        f"{args.frames} synthetic frames 960x540 (seed 990001, PNG), batch {args.batch}, the default model and "
        f"settings (flip test, image refinement), {args.threads} threads, {args.rounds} interleaved rounds; "
        + ("the baseline with this tree's embedded model; " if args.same_weights else "")
        + f"machine: {os.cpu_count()} CPUs, load average {load[0]:.2f} / {load[1]:.2f} before the runs.",
        "",
        f"| run | backend | frames/s (median) | each round | vs {rev} default | vs {rev} faster backend | model ms/frame "
        "| calibration + refinement ms/frame | Score | cameras | largest camera gap to the first row (px) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, *_ in configs:
        rs = runs[label]
        cams = _cameras(rs[0]["out"])
        st = rs[0]["stages"]
        gap = _max_camera_gap(reference, cams)
        lines.append(
            f"| {label} | {rs[0]['backend']} | {fps(label):.2f} | "
            + ", ".join(f"{x['frames'] / x['seconds']:.2f}" for x in rs)
            + f" | {fps(label) / base_default:.2f}x | {fps(label) / base_best:.2f}x | {st['model']:.0f} | "
            f"{st['calibrate'] + st['refine_image']:.0f} | {_score(cams, frames):.4f} | {len(cams)} | {gap:.2g} |"
        )
    mine, base = runs["this tree, default (`--backend auto`)"], runs[base_label]
    per_round = [(m["frames"] / m["seconds"]) / (b["frames"] / b["seconds"]) for m, b in zip(mine, base, strict=True)]
    lines += ["", f"Per round, this tree's default against {base_label}: "
              + ", ".join(f"{x:.2f}x" for x in per_round) + f" (median {float(np.median(per_round)):.2f}x)"]  # fmt: skip
    lines += ["", f"load average after the runs: {os.getloadavg()[0]:.2f}"]
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
