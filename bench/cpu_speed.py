"""End-to-end CPU speed of ``pitchcal calibrate``, this tree against an earlier revision, measured in one run.

    .venv/bin/python bench/cpu_speed.py [--baseline 07c4912] [--frames 40 96] [--rounds 3] [--markdown F]

Runs the ``pitchcal`` command itself (a whole process: start-up, model load, decoding, the default model with the
flip test, calibration, the marking-pixel refinement, the files written) with the ``--baseline`` revision's
``src/`` (``git archive``) or this tree's on ``PYTHONPATH``:

- **one image**: ``pitchcal calibrate IMG --out OUT``, wall time (what a user waits for one result);
- **N frames** for each ``--frames`` N: ``pitchcal calibrate DIR --out OUT`` on N synthetic 960x540 frames (seed
  990001, PNG, not timed), frames/s = N / wall time of the process;
- and for each, the CPU seconds of the process (user + system, all its threads), whose ratio to the baseline's
  moves less with the machine's load than the wall time's does (the processes of ``--workers`` would be left out:
  they are children of multiprocessing's fork server; no configuration here uses them).

Both revisions' ``src/`` are compiled to bytecode first (``compileall``), as ``pip install`` leaves a package, so
that no run compiles the modules it imports at start-up (an environment with ``PYTHONDONTWRITEBYTECODE`` would
otherwise compile them in every process: ~0.2 CPU s of this tree's one-image run). Each configuration runs once
untimed first (a revision that exports its model to ONNX on first use does it then, into its own cache, as a
user's second run finds it). Configurations take turns round after round, so a change
of the machine's load hits all of them; the tables give the median over rounds, each round, the ratio to the
baseline's default, the stages' own times per frame (results.jsonl), and the Score of the cameras against the
frames' exact ground truth (completeness x Acc@5 at 960x540).
"""

from __future__ import annotations

import argparse
import compileall
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402

SEED = 990001


def _pitchcal(src: Path, args: list[str], env_extra: dict[str, str]) -> tuple[float, float]:
    """Run the ``pitchcal`` script with ``src`` first on the path; its wall time and CPU time (user + system, all
    its threads; s). The CPU time moves less with the machine's load than the wall time does: a run that waits
    for a busy CPU spends the same CPU seconds, only later."""
    script = Path(sys.executable).with_name("pitchcal")
    env = {**os.environ, "PYTHONPATH": str(src), **env_extra}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([str(script), *args], env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise RuntimeError(f"pitchcal {' '.join(args)} failed ({res.returncode}):\n{res.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _stages(out: Path) -> dict[str, float]:
    import numpy as np

    from pitchcal._io import read_jsonl

    timings = [r["timings"] for r in read_jsonl(out / "results.jsonl", bad_lines="raise")]
    return {k: 1000 * float(np.mean([t.get(k, 0.0) for t in timings])) for k in ("model", "calibrate", "refine_image")}


def _score(out: Path, frames: list) -> float:
    import numpy as np

    from pitchcal.camera import Camera
    from pitchcal.evaluate import evaluate_camera

    acc = []
    for i, f in enumerate(frames):
        p = out / f"camera_{i:05d}.json"
        if p.is_file():
            acc.append(float(evaluate_camera(Camera.from_json(p), f.annotation, (960, 540), (5.0,)).accuracy[0]))
    return len(acc) / len(frames) * float(np.mean(acc)) if acc else 0.0


def _configs(rev: str, base_src: Path) -> list[tuple[str, Path, list[str]]]:
    """label, src, extra calibrate arguments; the first is the baseline's default."""
    return [
        (f"{rev} (starting commit), default", base_src, []),
        ("this tree, default (fp32)", REPO / "src", []),
        ("this tree, `--flip-below 1` (the flip test on every image)", REPO / "src", ["--flip-below", "1"]),
        ("this tree, `--precision int8`", REPO / "src", ["--precision", "int8"]),
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="07c4912", help="git revision to compare against (its src/)")
    ap.add_argument("--frames", type=int, nargs="+", default=[40, 96])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()

    import cv2
    import numpy as np

    from pitchcal.synth import render_frame

    rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", args.baseline], check=True,
                         capture_output=True, text=True).stdout.strip()  # fmt: skip
    tmp = Path(tempfile.mkdtemp(prefix="pitchcal-cpu-speed-"))
    base = tmp / "baseline"
    base.mkdir()
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "src"], check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(base)], input=archive.stdout, check=True)
    frames = [render_frame(SEED, i) for i in range(max(args.frames))]
    dirs = {}
    for n in args.frames:
        d = tmp / f"frames{n}"
        d.mkdir()
        for i, f in enumerate(frames[:n]):
            cv2.imwrite(str(d / f"{i:05d}.png"), f.image)
        dirs[n] = d
    one = dirs[min(args.frames)] / "00000.png"
    configs = _configs(rev, base / "src")
    for src in {src for _, src, _ in configs}:  # as installed: bytecode compiled once, not in every process
        compileall.compile_dir(str(src), quiet=1)
    env_of = {label: {"XDG_CACHE_HOME": str(tmp / f"cache{k}")} for k, (label, _, _) in enumerate(configs)}
    for label, src, extra in configs:  # warm-up: exports, caches, the OS's file cache
        _pitchcal(src, ["calibrate", str(one), "--out", str(tmp / "warm"), *extra], env_of[label])
    load = os.getloadavg()
    walls: dict[tuple[str, str], list[float]] = {}
    cpus: dict[tuple[str, str], list[float]] = {}
    last_out: dict[tuple[str, str], Path] = {}
    jobs = [("1 image", one)] + [(f"{n} frames", dirs[n]) for n in args.frames]
    for r in range(args.rounds):
        for job, inp in jobs:
            for k, (label, src, extra) in enumerate(configs):
                out = tmp / f"out_{k}_{job.replace(' ', '')}_{r}"
                w, c = _pitchcal(src, ["calibrate", str(inp), "--out", str(out), *extra], env_of[label])
                walls.setdefault((job, label), []).append(w)
                cpus.setdefault((job, label), []).append(c)
                last_out[(job, label)] = out
                print(f"round {r + 1} {job} {label}: {w:.2f} s, {c:.2f} CPU s", file=sys.stderr)
    lines = [
        f"# `pitchcal calibrate` end to end on the CPU, this tree against {rev} (`bench/cpu_speed.py`)",
        "",
        f"Whole processes of the `pitchcal` command, {args.rounds} interleaved rounds, default settings (flip test, "
        f"image refinement, batch 4); synthetic 960x540 frames (seed {SEED}, PNG); machine: {os.cpu_count()} CPUs, "
        f"load average {load[0]:.2f} / {load[1]:.2f} before the runs, {os.getloadavg()[0]:.2f} after.",
        "",
        "| run | job | wall s (median) | each round | frames/s | vs starting commit | CPU s (median; ratio) "
        "| model ms/frame | calibration + refinement ms/frame | Score | cameras |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for job, _ in jobs:
        n = 1 if job == "1 image" else int(job.split()[0])
        base_wall = float(np.median(walls[(job, configs[0][0])]))
        base_cpu = float(np.median(cpus[(job, configs[0][0])]))
        for label, *_ in configs:
            ws = walls[(job, label)]
            med = float(np.median(ws))
            out = last_out[(job, label)]
            st = _stages(out)
            ratio = f"{med / base_wall:.2f}x wall" if n == 1 else f"{base_wall / med:.2f}x frames/s"
            cpu = float(np.median(cpus[(job, label)]))
            score = "-" if n == 1 else f"{_score(out, frames[:n]):.4f}"
            lines.append(
                f"| {label} | {job} | {med:.2f} | {', '.join(f'{w:.2f}' for w in ws)} | {n / med:.2f} | {ratio} | "
                f"{cpu:.2f} ({cpu / base_cpu:.2f}x) | {st['model']:.0f} | {st['calibrate'] + st['refine_image']:.0f} | "
                f"{score} | "
                f"{len(list(out.glob('camera_*.json')))} |"
            )
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
