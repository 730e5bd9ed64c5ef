"""`pitchcal video` on the real broadcast clips: cameras, speed, jitter and marking alignment (label-free).

    PYTHONPATH=src .venv/bin/python bench/real_video.py [--clips a,b] [--max-frames N] [--src DIR] [--label L]
        [--out /tmp/pitchcal-realvideo] [--extra "--keyframes 1"] [--report bench/results/real_video.md]

Runs ``pitchcal video`` (the source tree ``--src``, default this one) on each clip of
``../shared/data/real-clips`` (with ``--max-frames N``: its first N frames, copied losslessly to an FFV1 file under
``--out``, so that development runs stay short). The run folder ``--out/L/<clip>`` keeps ``raw.jsonl``: a rerun
re-stabilises from the cached per-frame results without running the model (its frames/s, from the first run, are
kept in ``bench_fps.json``). Figures, for the stabilised track (``cameras.jsonl``) and the per-frame one
(``raw.jsonl``):

- jitter: for each frame t with cameras at t-1, t, t+1 in one shot, the median over the pitch grid points (every
  5 m, z = 0) visible in frame t of |p(t-1) - 2 p(t) + p(t+1)| in the video's pixels; median and p90 over frames.
- alignment: the share of samples along the projected ground markings (every 6 px at 960 wide) that lie within
  3 px at 1280 wide (2.25 px at 960) of a marking pixel, the marking pixels as
  :func:`pitchcal.evidence.marking_evidence` finds them on the frame resized to 960 wide (:func:`metric_frame`);
  pooled over the frames where the track has a camera ("own"), and over the frames where both tracks have one ("same").

Each run appends its rows to ``--out/rows.jsonl``; ``--report`` writes the markdown table of every row there.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from pitchcal._io import read_jsonl

CLIPS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real-clips"
if not CLIPS.is_dir():
    CLIPS = Path("/work/shared/data/real-clips")
ALIGN_PX_1280 = 3.0
METRIC_WIDTH = 960
PITCHCAL = [sys.executable, "-c", "from importlib.metadata import entry_points as e; "
            "(p,) = e(group='console_scripts', name='pitchcal'); p.load()()"]  # fmt: skip
"""The `pitchcal` program of the tree first on PYTHONPATH, through the installed console script's entry point:
also for an older tree (``--src``) that has no ``python -m pitchcal``."""


def first_frames(src: Path, n: int, out: Path) -> Path:
    """The first ``n`` frames of ``src`` as a lossless FFV1 file (made once)."""
    dst = out / "_src" / f"{src.stem}_first{n}.avi"
    if dst.exists():
        return dst
    dst.parent.mkdir(parents=True, exist_ok=True)
    cap = cv2.VideoCapture(str(src))
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    tmp = dst.with_suffix(".part.avi")
    w = None
    for _ in range(n):
        ok, img = cap.read()
        if not ok:
            break
        if w is None:
            w = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"FFV1"), fps, (img.shape[1], img.shape[0]))
        w.write(img)
    cap.release()
    assert w is not None, f"{src}: no frame"
    w.release()
    tmp.rename(dst)
    return dst


def run_video(video: Path, run_dir: Path, src_tree: Path, extra: list[str]) -> tuple[float, float, int]:
    """``pitchcal video`` from ``src_tree`` -> (frames/s from its summary, CPU seconds of the whole process
    (start-up included), exit code). CPU seconds compare codes on a machine whose load changes (wall-clock
    frames/s then depend on the other jobs). They leave out the processes of ``--workers``: those are children of
    multiprocessing's fork server, and ``RUSAGE_CHILDREN`` counts only children that were waited for."""
    path = [str(src_tree / "src")] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(path))  # the tree first; the rest (e.g. matplotlib) after
    cmd = [*PITCHCAL, "video", str(video), "--out", str(run_dir)]
    t0 = time.perf_counter()
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    p = subprocess.run(cmd + extra, env=env, capture_output=True, text=True)
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter() - t0
    cpu = (ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime)
    if p.returncode not in (0, 3):
        print(p.stderr[-3000:], file=sys.stderr)
    summ = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {}
    fps_file = run_dir / "bench_fps.json"
    if summ.get("frames_resumed", 1) == 0 and summ.get("frames_processed", 0) > 0:
        fps_file.write_text(json.dumps({"fps": summ["frames_per_second"], "wall": wall, "cpu": cpu}))
    fps = json.loads(fps_file.read_text())["fps"] if fps_file.exists() else float("nan")
    return fps, cpu, p.returncode


def load_tracks(run_dir: Path) -> tuple[dict[int, object], dict[int, object], dict[int, int]]:
    """(stabilised cameras by frame, per-frame cameras by frame, shot by frame)."""
    from pitchcal.video import FrameCalibration, read_cameras_jsonl

    stab, shot = {}, {}
    for i, (cam, rec) in read_cameras_jsonl(run_dir / "cameras.jsonl").items():
        stab[i] = cam
        shot[i] = int(rec.get("shot", 0))
    raw = {}
    for rec in read_jsonl(run_dir / "raw.jsonl"):  # the head line (the run's settings) is no frame
        try:
            r = FrameCalibration.from_record(rec)
        except (KeyError, TypeError, ValueError):
            continue
        raw[r.index] = r.camera
    return stab, raw, shot


def jitter(cams: dict[int, object], shot: dict[int, int], wh: tuple[int, int]) -> list[float]:
    """Per frame t (cameras at t-1, t, t+1 in one shot): :func:`pitchcal.video.second_difference_px`."""
    from pitchcal.video import second_difference_px

    idx = sorted(shot)
    v = second_difference_px([cams.get(i) for i in idx], [shot[i] for i in idx], wh)  # type: ignore[misc]
    return [float(x) for x in v if np.isfinite(x)]


def alignment_counts(cam, ev_dist: np.ndarray, wh: tuple[int, int]) -> tuple[int, int]:
    """(samples in view, samples within the alignment distance) of a camera on one frame."""
    from pitchcal.evidence import projected_samples

    h, w = ev_dist.shape
    smp = projected_samples(cam.rescaled((w, h), from_wh=wh), (w, h), 6.0)
    if len(smp) == 0:
        return 0, 0
    xy = np.clip(np.rint(smp.pixels).astype(int), 0, [w - 1, h - 1])
    tol = ALIGN_PX_1280 * w / 1280.0
    return len(xy), int((ev_dist[xy[:, 1], xy[:, 0]] <= tol).sum())


def metric_frame(img: np.ndarray) -> np.ndarray:
    """The frame the alignment is measured on: 960 wide, whatever the calibration frame (a portrait frame's is
    540 high: ``pitchcal.evidence.calibration_size``), so that every code's cameras meet one definition."""
    h, w = img.shape[:2]
    wh = (METRIC_WIDTH, max(2, round(METRIC_WIDTH * h / w)))
    return img if (w, h) == wh else cv2.resize(img, wh, interpolation=cv2.INTER_AREA)


def measure(video: Path, run_dir: Path, versus: Path | None = None) -> dict[str, object]:
    """The figures of one run folder (module docstring); with ``versus`` (another code's run folder of the same
    clip), both stabilised tracks' alignment on the frames where both have a camera, too (``a_common``)."""
    from pitchcal.evidence import marking_evidence

    stab, raw, shot = load_tracks(run_dir)
    other = load_tracks(versus)[0] if versus is not None else {}
    common = np.zeros((2, 2))  # [this run, versus] x (samples, on)
    cap = cv2.VideoCapture(str(video))
    wh = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    # alignment counts: [own stab, own raw, same stab, same raw] x (samples, on)
    acc = np.zeros((4, 2))
    i = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        cs, cr = stab.get(i), raw.get(i)
        if cs is not None or cr is not None:
            ev = marking_evidence(metric_frame(img))
            dist = cv2.distanceTransform(np.where(ev.mask, 0, 255).astype(np.uint8), cv2.DIST_L2, 3)
            rs = alignment_counts(cs, dist, wh) if cs is not None else (0, 0)
            rr = alignment_counts(cr, dist, wh) if cr is not None else (0, 0)
            acc[0] += rs
            acc[1] += rr
            if cs is not None and cr is not None:
                acc[2] += rs
                acc[3] += rr
            if cs is not None and other.get(i) is not None:
                common[0] += rs
                common[1] += alignment_counts(other[i], dist, wh)
        i += 1
    cap.release()
    share = [float(a[1] / a[0]) if a[0] else float("nan") for a in acc]
    js, jr = jitter(stab, shot, wh), jitter(raw, shot, wh)

    def q(v: list[float], p: float) -> float:
        return float(np.percentile(v, p)) if v else float("nan")

    summ = json.loads((run_dir / "summary.json").read_text())
    return {
        "frames": summ.get("frames_processed"),
        "cam_raw": sum(c is not None for c in raw.values()),
        "cam_stab": sum(c is not None for c in stab.values()),
        "shots": len(summ.get("shots", [])),
        "j_stab_med": q(js, 50), "j_stab_p90": q(js, 90), "j_raw_med": q(jr, 50), "j_raw_p90": q(jr, 90),
        "a_stab": share[0], "a_raw": share[1], "a_stab_same": share[2], "a_raw_same": share[3],
        "image_check": summ.get("image_check"), "exit_truncated": summ.get("truncated"),
        **({"a_common": float(common[0, 1] / common[0, 0]) if common[0, 0] else float("nan"),
            "a_common_versus": float(common[1, 1] / common[1, 0]) if common[1, 0] else float("nan"),
            "common_frames": sum(1 for k in stab if stab[k] is not None and other.get(k) is not None),
            "versus": str(versus)} if versus is not None else {}),
    }  # fmt: skip


def report(rows: list[dict[str, object]], path: Path) -> None:
    head = (
        "| label | clip | frames | cameras per-frame / stabilised | frames/s | jitter med per-frame -> stab px "
        "| jitter p90 per-frame -> stab px (ratio) | alignment per-frame -> stab (own frames) | same frames |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        ratio = r["j_stab_p90"] / r["j_raw_p90"] if r["j_raw_p90"] else float("nan")  # type: ignore[operator]
        lines.append(
            f"| {r['label']} | {r['clip']} | {r['frames']} | {r['cam_raw']} / {r['cam_stab']} | {r['fps']:.2f} "
            f"| {r['j_raw_med']:.2f} -> {r['j_stab_med']:.2f} | {r['j_raw_p90']:.2f} -> {r['j_stab_p90']:.2f} "
            f"({ratio:.2f}) | {r['a_raw']:.4f} -> {r['a_stab']:.4f} | {r['a_raw_same']:.4f} -> {r['a_stab_same']:.4f} |"
        )
    text = path.read_text() if path.exists() else ""
    marker = "<!-- rows -->"
    body = head + "\n".join(lines) + "\n"
    if marker in text:
        text = text.split(marker)[0] + marker + "\n" + body
    else:
        text = text + "\n" + marker + "\n" + body
    path.write_text(text)


def _keyframes(run_dir: Path) -> str:
    """"model / followed" frames of a timed run (its summary as timed: a re-stabilised folder keeps it)."""
    for name in ("summary_timed.json", "summary.json"):
        f = run_dir / name
        if f.exists():
            k = json.loads(f.read_text()).get("keyframes")
            return f"{k['model']} / {k['followed']}" if k else "all / 0"
    return "?"


def pair_report(rows: list[dict[str, object]], base: str, tree: str, out: Path, stab: str = "") -> str:
    """The side-by-side table of two labels run clip by clip: speed from their timed runs (CPU seconds less the
    start-up, a 2-frame run of label ``startup-<name>`` with the ``pair-`` prefix dropped), the cameras, jitter
    and alignment of ``base`` and of ``stab`` (default ``tree``: a label whose folders re-stabilise tree's
    per-frame results with later code)."""

    def startup(label: str) -> float:
        r = [x for x in rows if x["label"] == "startup-" + label.removeprefix("pair-")]
        return float(r[-1]["cpu_s"]) if r else 0.0  # type: ignore[arg-type]

    s0, s1 = startup(base), startup(tree)
    by = {(r["label"], r["clip"]): r for r in rows}
    lines = [
        f"Start-up CPU (a 2-frame run, subtracted): {base} {s0:.1f} s, {tree} {s1:.1f} s.\n",
        "| clip | cameras per-frame / stab: base -> tree | CPU ms/frame base -> tree (speed-up) | frames/s (wall) "
        "base -> tree | jitter p90 per-frame -> stab px: base; tree (ratio) | alignment per-frame -> stab: base; "
        "tree | model / followed frames |",
        "|---|---|---|---|---|---|---|",
    ]
    for (label, clip), b in sorted(by.items(), key=lambda kv: str(kv[0][1])):
        t, f = by.get((tree, clip)), by.get((stab or tree, clip))
        if label != base or t is None or f is None:
            continue
        n = int(b["frames"] or 0)  # type: ignore[call-overload]
        cb = (float(b["cpu_s"]) - s0) / max(n, 1) * 1e3  # type: ignore[arg-type]
        ct = (float(t["cpu_s"]) - s1) / max(n, 1) * 1e3  # type: ignore[arg-type]
        rt = f["j_stab_p90"] / f["j_raw_p90"] if f["j_raw_p90"] else float("nan")  # type: ignore[operator]
        kf = _keyframes(out / str(stab or tree) / f"{clip}_first{t['max_frames']}")
        lines.append(
            f"| {clip} | {b['cam_raw']}/{b['cam_stab']} -> {f['cam_raw']}/{f['cam_stab']} | {cb:.0f} -> {ct:.0f} "
            f"({cb / ct:.2f}x) | {b['fps']:.2f} -> {t['fps']:.2f} | {b['j_raw_p90']:.2f} -> {b['j_stab_p90']:.2f}; "
            f"{f['j_raw_p90']:.2f} -> {f['j_stab_p90']:.2f} ({rt:.2f}) | {b['a_raw']:.4f} -> {b['a_stab']:.4f}; "
            f"{f['a_raw']:.4f} -> {f['a_stab']:.4f} | {kf} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", default="", help="comma-separated clip stems (default: all)")
    ap.add_argument("--max-frames", type=int, default=0, help="only the first N frames of each clip")
    ap.add_argument("--src", type=Path, default=Path(__file__).resolve().parents[1], help="source tree to run")
    ap.add_argument("--label", default="tree")
    ap.add_argument("--out", type=Path, default=Path("/tmp/pitchcal-realvideo"))
    ap.add_argument("--extra", default="", help="more `pitchcal video` options")
    ap.add_argument("--fresh", action="store_true", help="remove the run folder first (time the model again)")
    ap.add_argument("--report", type=Path, default=None, help="write the markdown table of every row here")
    ap.add_argument("--measure-only", action="store_true", help="do not run pitchcal video")
    ap.add_argument("--pair", default="", help="with --report: BASE,TREE[,STAB] labels: the side-by-side table")
    ap.add_argument("--versus", default="", help="another label: both stabilised tracks' alignment on the frames "
                    "both have a camera (its run folder of each clip must exist)")  # fmt: skip
    args = ap.parse_args()
    if not (args.src / "src" / "pitchcal").is_dir():  # else the installed pitchcal would run, unnoticed
        ap.error(f"--src {args.src}: no src/pitchcal in it (give the tree's root, the folder that holds src/)")
    clips = sorted(CLIPS.glob("*.mp4"))
    if args.clips:
        want = set(args.clips.split(","))
        clips = [c for c in clips if c.stem in want]
    args.out.mkdir(parents=True, exist_ok=True)
    for clip in clips:
        video = first_frames(clip, args.max_frames, args.out) if args.max_frames else clip
        run_dir = args.out / args.label / (clip.stem + (f"_first{args.max_frames}" if args.max_frames else ""))
        if args.fresh and run_dir.exists():
            import shutil

            shutil.rmtree(run_dir)
        fps, cpu, rc = (float("nan"), float("nan"), 0)
        if not args.measure_only:
            fps, cpu, rc = run_video(video, run_dir, args.src, args.extra.split())
        else:
            f = run_dir / "bench_fps.json"
            fps = json.loads(f.read_text())["fps"] if f.exists() else float("nan")
        row = {"label": args.label, "clip": clip.stem, "max_frames": args.max_frames, "rc": rc, "fps": fps,
               "cpu_s": cpu, "when": time.strftime("%Y-%m-%d %H:%M"), "load": os.getloadavg()[0],
               **measure(video, run_dir, args.out / args.versus / run_dir.name if args.versus else None)}  # fmt: skip
        print(json.dumps(row), flush=True)
        with open(args.out / "rows.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
    if args.report:
        rows = read_jsonl(args.out / "rows.jsonl", bad_lines="raise")
        latest: dict[tuple[str, str, int], dict[str, object]] = {}
        for r in rows:
            latest[(r["label"], r["clip"], r["max_frames"])] = r
        if args.pair:
            base, tree, *stab = args.pair.split(",")
            text = args.report.read_text() if args.report.exists() else ""
            marker = "<!-- pair -->"
            table = marker + "\n" + pair_report(list(latest.values()), base, tree, args.out, *stab)
            args.report.write_text(text.split(marker)[0] + table if marker in text else text + "\n" + table)
        else:
            report(list(latest.values()), args.report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
