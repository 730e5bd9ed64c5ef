"""Memory stays bounded: peak and sampled RSS of `pitchcal video` on a 4K video and of `pitchcal calibrate` on
folders of 1,000 and 10,000 images, at two lengths each, so that growth with the input's length shows.

    PYTHONPATH=src .venv/bin/python bench/memory_bounds.py [--frames 120,360] [--images 1000,10000]
        [--work /tmp/pitchcal-memory] [--report bench/results/memory.md]

- 4K video: a synthetic four-shot sequence rendered at 960x540 and written at 3840x2160 (H.264), run by `pitchcal
  video` with the shipped model and ``--overlay`` (the overlay video is written at the input's 4K size).
- Image folders: ``N`` JPEGs (960x540; 20 rendered frames, hard-linked under ``N`` names). The shipped model would
  take about 0.3 s an image here, so these runs use a stand-in ONNX model (made by this script, with the shipped
  model's metadata) that returns, for every image, the shipped model's heatmaps of one rendered frame: the whole
  folder machinery runs as in a real run (listing, reading and resizing each image, decoding the heatmaps,
  calibrating, the image refinement, writing camera_<id>.json and results.jsonl, resume bookkeeping), at a few
  tenths of a second an image. ``--no-flip-test``, since the stand-in's maps are not mirror-consistent. The
  folder sizes of ``--full-images`` run with the default solver, those of ``--images`` with :data:`LEAN`.

Peak RSS is the process's high-water mark (``VmHWM`` of ``/proc/PID/status``, sampled every 0.1 s to the end); RSS
(``VmRSS``) is reported at 10% and at 90% of the run's length, whose difference is the growth over most of the run.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

SRC = Path(__file__).resolve().parents[1] / "src"
ENV = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
DISTINCT_IMAGES = 20
DEFAULT: list[str] = []
LEAN = ["--no-refine-image", "--no-lines"]
"""The solver without its per-image refinement against the marking pixels and the lines' second opinion: a
third of the default's time an image, so that 10,000 images run in minutes."""


def rss_mb(pid: int) -> tuple[float, float] | None:
    """(resident, its high-water mark) of process ``pid`` in MB, from /proc/PID/status."""
    try:
        fields = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines())
        return int(fields["VmRSS"].split()[0]) / 1024.0, int(fields["VmHWM"].split()[0]) / 1024.0
    except (OSError, KeyError, ValueError):
        return None


def measure(cmd: list[str]) -> dict:
    """Run ``cmd``; its peak RSS (MB), wall time and RSS sampled at 10% / 90% of the run.

    The peak is the process's own high-water mark (VmHWM, sampled to its end), not ``wait4``'s ``ru_maxrss``:
    Linux carries the latter across ``exec`` from the forked copy of this script, which is larger than a small
    command."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    samples: list[tuple[float, float]] = []
    peak = [0.0]
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            r = rss_mb(p.pid)
            if r is not None:
                samples.append((time.perf_counter() - t0, r[0]))
                peak[0] = max(peak[0], r[1])
            done.wait(0.1)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    err = p.stderr.read() if p.stderr else ""
    code = p.wait()
    done.set()
    th.join()
    wall = time.perf_counter() - t0
    if code != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {code}: {err[-2000:]}")

    def at(frac: float) -> float:
        ts = np.array([t for t, _ in samples])
        return float(np.array([r for _, r in samples])[int(np.argmin(np.abs(ts - frac * wall)))])

    return {"peak_mb": round(peak[0], 1), "wall_s": round(wall, 1),
            "rss10_mb": round(at(0.1), 1), "rss90_mb": round(at(0.9), 1)}  # fmt: skip


def make_4k_video(work: Path, frames: int) -> Path:
    """The synthetic sequence's first ``frames`` frames at 3840x2160 (made once)."""
    from pitchcal.synth.sequence import SequenceConfig, write_sequence
    from pitchcal.video import VideoWriter, iter_video

    dst = work / f"video4k_{frames}.mp4"
    if dst.exists():
        return dst
    seq = work / f"seq{frames}"
    if not (seq / "sequence.json").exists():
        seconds = frames / 25.0 / 4
        write_sequence(seq, 3, SequenceConfig(shots=4, shot_seconds=(seconds, seconds), annotations=False))
    w = VideoWriter(dst, 25.0, (3840, 2160))
    for _, _, img in iter_video(seq / "sequence.mp4"):
        w.write(img)
    w.close()
    return dst


def stand_in_model(work: Path, image: np.ndarray) -> Path:
    """An ONNX model with the shipped model's input, output and metadata whose output is, for every image, the
    shipped model's heatmaps of ``image`` (see the module docstring)."""
    import onnx
    import onnxruntime as ort
    from onnx import TensorProto, helper, numpy_helper

    from pitchcal.pipeline.detector import model_input
    from pitchcal.pipeline.networks import shipped_onnx

    dst = work / "stand_in_keypoints.onnx"
    if dst.exists():
        return dst
    shipped = shipped_onnx("keypoints")
    assert shipped is not None
    sess = ort.InferenceSession(str(shipped), providers=["CPUExecutionProvider"])
    meta = sess.get_modelmeta().custom_metadata_map
    wh = tuple(json.loads(meta["pitchcal"])["input_wh"])
    maps = sess.run(None, {"image": model_input([image], wh)})[0]
    nodes = [
        helper.make_node("ReduceMean", ["image"], ["m"], axes=[1, 2, 3], keepdims=1),
        helper.make_node("Mul", ["m", "zero"], ["z"]),
        helper.make_node("Add", ["z", "maps"], ["heatmaps"]),
    ]
    graph = helper.make_graph(
        nodes, "stand_in",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["batch", 3, wh[1], wh[0]])],
        [helper.make_tensor_value_info("heatmaps", TensorProto.FLOAT, ["batch", *maps.shape[1:]])],
        [numpy_helper.from_array(np.zeros((1, 1, 1, 1), np.float32), "zero"),
         numpy_helper.from_array(maps.astype(np.float32), "maps")],
    )  # fmt: skip
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    helper.set_model_props(model, dict(meta))
    onnx.save(model, str(dst))
    return dst


def make_folder(work: Path, n: int, sources: list[Path]) -> Path:
    """``n`` images: hard links to ``sources`` under ``n`` names (made once)."""
    folder = work / f"images{n}"
    if folder.is_dir() and len(list(folder.iterdir())) == n:
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    for i in range(n):
        os.link(sources[i % len(sources)], folder / f"img{i:05d}.jpg")
    return folder


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", default="120,360")
    ap.add_argument("--images", default="1000,10000", help="folder sizes run with the lean solver")
    ap.add_argument("--full-images", default="1000", help="folder sizes run with the default solver")
    ap.add_argument("--work", type=Path, default=Path("/tmp/pitchcal-memory"))
    ap.add_argument("--report", type=Path, default=None)
    args = ap.parse_args()
    import cv2

    from pitchcal.synth import render_frame

    args.work.mkdir(parents=True, exist_ok=True)
    py = [sys.executable, "-m", "pitchcal"]
    rows = []
    for n in [int(v) for v in args.frames.split(",") if v]:
        video = make_4k_video(args.work, n)
        out = args.work / f"video_out{n}"
        shutil.rmtree(out, ignore_errors=True)
        m = measure([*py, "video", str(video), "--overlay", "--out", str(out)])
        frames = json.loads((out / "summary.json").read_text())["frames_processed"]
        rows.append({"what": f"`pitchcal video --overlay`, 3840x2160, {frames} frames", **m})
        print(json.dumps(rows[-1]), flush=True)
    sources = []
    for i in range(DISTINCT_IMAGES):
        p = args.work / "sources" / f"s{i:02d}.jpg"
        if not p.exists():
            p.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(p), render_frame(77, i).image)
        sources.append(p)
    model = stand_in_model(args.work, cv2.imread(str(sources[0])))
    runs = [(int(v), DEFAULT) for v in args.full_images.split(",") if v]
    runs += [(int(v), LEAN) for v in args.images.split(",") if v]
    for n, solver in runs:
        folder = make_folder(args.work, n, sources)
        out = args.work / f"calibrate_out{n}"
        shutil.rmtree(out, ignore_errors=True)
        m = measure([*py, "calibrate", str(folder), "--weights-keypoints", str(model), "--no-flip-test",
                     *solver, "--out", str(out)])  # fmt: skip
        s = json.loads((out / "summary.json").read_text())
        what = "default solver" if solver == DEFAULT else "`" + " ".join(solver) + "`"
        rows.append(
            {"what": f"`pitchcal calibrate`, {n} images ({s['found']} cameras), stand-in model, {what}", **m}
        )
        print(json.dumps(rows[-1]), flush=True)
    lines = [
        "# Memory bounds",
        "",
        f"`bench/memory_bounds.py --frames {args.frames} --images {args.images}` (see its docstring: synthetic "
        "inputs; the image folders with a stand-in model that returns one frame's real heatmaps, so that the "
        "folder machinery runs at full length in minutes).",
        "",
        "| run | wall s | peak RSS MB | RSS at 10% MB | RSS at 90% MB |",
        "|---|---|---|---|---|",
        *(
            f"| {r['what']} | {r['wall_s']} | {r['peak_mb']} | {r['rss10_mb']} | {r['rss90_mb']} |"
            for r in rows
        ),
    ]
    emit(lines, args.report)


if __name__ == "__main__":
    main()
