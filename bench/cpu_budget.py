"""Where a frame's CPU goes in ``pitchcal calibrate``, and the frames/s the 2 cores allow at best, measured in one run.

    .venv/bin/python bench/cpu_budget.py [--frames 48] [--rounds 3] [--markdown F]

A batch run is CPU-bound: two batches are in flight (one in the model while the other is calibrated), so its
frames/s cannot beat (CPUs) / (CPU seconds a frame needs). This script measures those CPU seconds stage by stage,
each on its own (wall and CPU time of this process, which counts all its threads), on synthetic 960x540 frames
(seed 990001, as ``bench/cpu_speed.py``):

- **the model pass** (ONNX Runtime, the shipped fp32 model, batch 1 / 4 / 8) with 2 intra-op threads and with 1,
  and two 1-thread passes at once (two threads of this process, as ``PITCHCAL_THREADS=1`` runs them);
- **ONNX Runtime's own profile** of 1-thread batch-4 passes: the share of each operator type, and of the backbone's
  nodes (``/backbone/...``) against the others (the input's normalisation and padding, the head's upsampling and
  1x1 convolutions, the softmax, layout reorders);
- **the other stages** of one image: PNG decoding (``cv2.imread``), the model input (resize, letterbox), the heatmap
  decoding, and the solver (``FrameSolver.solve``: calibration and the marking-pixel refinement; the first frames
  warm it up).

The stages are timed ``--rounds`` times, interleaved; the tables give the median. The floor is the sum of the
stages' CPU per frame (the flip test's second pass on the frames it mirrors not included) over the CPUs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402

SEED = 990001


def _clock(fn: Callable[[], object], n: int) -> tuple[float, float]:
    """(wall s, process CPU s) of ``n`` calls of ``fn``, after one untimed call."""
    fn()
    w, c = time.perf_counter(), time.process_time()
    for _ in range(n):
        fn()
    return time.perf_counter() - w, time.process_time() - c


def _session(path: Path, threads: int, profile: str | None = None):  # noqa: ANN202 - onnxruntime's own type
    """A session with pitchcal's own options (:func:`pitchcal.pipeline.networks.session_options`), profiling when
    ``profile`` names a file prefix."""
    import onnxruntime as ort

    from pitchcal.pipeline.networks import session_options

    opts = session_options(threads)
    if profile:
        opts.enable_profiling = True
        opts.profile_file_prefix = profile
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def _concurrent(sess, x, passes: int) -> tuple[float, float]:  # noqa: ANN001
    """(wall s, CPU s) of ``passes`` passes of ``x`` in each of two threads at once."""

    def work() -> None:
        for _ in range(passes):
            sess.run(None, {"image": x})

    sess.run(None, {"image": x})
    w, c = time.perf_counter(), time.process_time()
    threads = [threading.Thread(target=work) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return time.perf_counter() - w, time.process_time() - c


def _op_shares(path: Path, x) -> tuple[Counter[str], float, float]:  # noqa: ANN001
    """ONNX Runtime's profile of 4 passes at 1 thread: per operator type's kernel time, the backbone's and the
    other nodes'."""
    with tempfile.TemporaryDirectory() as tmp:
        sess = _session(path, 1, profile=str(Path(tmp) / "ort"))
        for _ in range(5):
            sess.run(None, {"image": x})
        events = json.loads(Path(sess.end_profiling()).read_text())
    ops: Counter[str] = Counter()
    backbone = other = 0.0
    warm = [e for e in events if e.get("cat") == "Node" and e["name"].endswith("_kernel_time")]
    per_pass = len(warm) // 5
    for e in warm[per_pass:]:  # the first pass warms up
        ops[e["args"]["op_name"]] += e["dur"]
        if e["name"].startswith("/backbone/"):
            backbone += e["dur"]
        else:
            other += e["dur"]
    return ops, backbone, other


def _model_label(threads: int, batch: int) -> str:
    return f"model pass, {threads} thread{'s' if threads > 1 else ''}, batch {batch}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=48, help="synthetic frames for the solver's stage")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()

    import cv2
    import numpy as np

    import pitchcal
    from pitchcal.synth import render_frame

    cal = pitchcal.Calibrator()
    det, solver = cal.detector, cal.frame_solver
    model = Path(det.keypoint_net.path)
    tmp = Path(tempfile.mkdtemp(prefix="pitchcal-cpu-budget-"))
    frames = [render_frame(SEED, i) for i in range(args.frames)]
    paths = []
    for i, f in enumerate(frames):
        paths.append(tmp / f"{i:05d}.png")
        cv2.imwrite(str(paths[-1]), f.image)
    imgs = [cv2.imread(str(p)) for p in paths]
    kps = [det.detect_direct(imgs[k : k + 4])[0] for k in range(0, len(imgs), 4)]
    keypoints = np.concatenate(kps)
    for i in range(3):  # the solver's first calls import SciPy's optimisers
        solver.solve("warm", imgs[i], keypoints[i], None)

    sessions = {t: _session(model, t) for t in (1, 2)}
    batches = {b: det._inputs(imgs[:b])[0] for b in (1, 4, 8)}
    rows: dict[str, list[tuple[float, float]]] = {}

    def add(label: str, wall: float, cpu: float, per: int) -> None:
        rows.setdefault(label, []).append((1000 * wall / per, 1000 * cpu / per))

    b4 = imgs[:4]
    maps = det._forward(batches[4], None, mirror=False)
    for _ in range(args.rounds):
        for t, sess in sessions.items():
            for b, x in batches.items():
                n = max(1, 8 // b)
                w, c = _clock(lambda s=sess, x=x: s.run(None, {"image": x}), n)
                add(_model_label(t, b), w, c, n * b)
        w, c = _concurrent(sessions[1], batches[4], 2)
        add("model pass, two 1-thread passes at once, batch 4", w, c, 2 * 2 * 4)
        w, c = _clock(lambda: [cv2.imread(str(p)) for p in paths[:4]], 2)
        add("PNG decoding (cv2.imread, 960x540)", w, c, 8)
        w, c = _clock(lambda: det._inputs(b4), 2)
        add("model input (resize, letterbox)", w, c, 8)
        w, c = _clock(lambda: det._decode(b4, *maps), 2)
        add("heatmap decoding", w, c, 8)
        w, c = _clock(lambda: [solver.solve(str(i), im, kp, None) for i, (im, kp) in
                               enumerate(zip(imgs, keypoints, strict=True))], 1)  # fmt: skip
        add(f"solver (calibration + image refinement), {args.frames} frames", w, c, args.frames)

    med = {k: (statistics.median(v[0] for v in vs), statistics.median(v[1] for v in vs)) for k, vs in rows.items()}
    ops, backbone, other = _op_shares(model, batches[4])
    total_op = sum(ops.values())
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    rest = sum(cpu for k, (_, cpu) in med.items() if not k.startswith("model pass"))  # every stage but the model
    lines = [
        f"Synthetic 960x540 frames (seed {SEED}), the shipped fp32 model; {args.rounds} interleaved rounds, medians; "
        f"machine: {cpus} CPUs, load average {os.getloadavg()[0]:.2f} after the runs.",
        "",
        "| stage | wall ms per frame | CPU ms per frame | each round (wall / CPU) |",
        "|---|---|---|---|",
    ]
    for k, (w, c) in med.items():
        each = ", ".join(f"{a:.1f} / {b:.1f}" for a, b in rows[k])
        lines.append(f"| {k} | {w:.1f} | {c:.1f} | {each} |")
    lines += ["", "ONNX Runtime's profile of the model pass (1 thread, batch 4): "
              f"backbone {100 * backbone / total_op:.1f}%, the rest (input normalisation, head, softmax) "
              f"{100 * other / total_op:.1f}% of the kernel time.", "",
              "| operator | share |", "|---|---|"]  # fmt: skip
    lines += [f"| {op} | {100 * t / total_op:.1f}% |" for op, t in ops.most_common(10)]
    lines.append("")
    for t in (2, 1):
        model_cpu = med[_model_label(t, 4)][1]
        per = model_cpu + rest
        lines.append(f"- with {t}-thread model passes: {model_cpu:.1f} (model) + {rest:.1f} (the other stages) = "
                     f"{per:.1f} CPU ms a frame: at best {1000 * cpus / per:.2f} frames/s on {cpus} CPUs.")  # fmt: skip
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
