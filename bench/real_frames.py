"""Real broadcast frames -> cameras, scored against hand-labelled pitch points, overall and per clip.

    .venv/bin/python bench/real_frames.py [--data runs/data/real-kp32] [--split valid]
        [--weights-keypoints F] [--baseline REV_OR_FILE ...] [--threads N] [--markdown F]

Runs exactly what a user runs, ``pitchcal calibrate FRAMES --out DIR`` with the defaults (flip test, the
default solver), on the frames of ``--split`` (``valid``: the clips held out from training, chosen by a fixed
hash of the clip name in ``tools/split_by_clip.py``), then ``pitchcal evaluate-points``' metric: completeness,
pck@5/10/20 (labelled points within t px), all@t (frames whose every labelled point is within t px, over all
frames) and the median of the per-frame median errors. ``--baseline`` adds other models beside the default: a
weights file, or a git revision whose embedded ``default_keypoints.safetensors`` is taken (e.g. the
synthetic-only model of an earlier commit); ``+norefine`` after it runs that model without the marking-pixel
refinement (``--no-refine-image``); ``--backend`` is ``pitchcal calibrate``'s (``PYTHONPATH=OTHER/src`` runs another
checkout's code with this script). When ``--data`` does not exist it is made from
``../shared/data/real-kp32`` (import + clip split), as ``configs/real_keypoints.yaml`` describes.

Data: ``real-kp32``, "soccer-field-localization" v9 by adzuki on Roboflow Universe, CC BY 4.0.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402

SHARED = REPO.parent / "shared" / "data" / "real-kp32"
METRICS = ("completeness", "pck@5", "pck@10", "all@5", "all@10", "all@20", "median_px")


def _prepare(data: Path) -> None:
    from pitchcal.datasets.kp32 import split_by_clip

    imported = data.parent / f"{data.name}-all"
    if not (imported / "labels.jsonl").is_file():
        subprocess.run([sys.executable, "-m", "pitchcal", "import-keypoints", str(SHARED), "--out", str(imported),
                        "--no-progress"], check=True)  # fmt: skip
    split_by_clip(imported, data)


def weights_from_spec(spec: str, tmp: Path) -> Path:
    """A weights file, or ``REV`` = the embedded default model at git revision REV."""
    p = Path(spec)
    if p.is_file():
        return p
    out = tmp / f"{spec.replace('/', '_')}.safetensors"
    blob = subprocess.run(
        ["git", "-C", str(REPO), "show", f"{spec}:src/pitchcal/data/default_keypoints.safetensors"],
        check=True, capture_output=True,
    ).stdout  # fmt: skip
    out.write_bytes(blob)
    return out


def _run(name: str, weights: Path | None, frames: Path, labels: list, out: Path, refine: bool = True,
         backend: str = "auto", precision: str = "auto", threads: int | None = None,
         flip_test: bool = True, flip_below: float = 0.9) -> dict:  # fmt: skip
    from pitchcal.evaluate.point_metric import evaluate_points, summarise
    from pitchcal.pipeline import Calibrator
    from pitchcal.pipeline.folder import calibrate_folder, collect_inputs

    t0 = time.perf_counter()  # what `pitchcal calibrate FRAMES --out OUT` runs, from the Calibrator's creation on
    cal = Calibrator(weights, refine_image=refine, backend=backend, precision=precision, threads=threads,
                     flip_test=flip_test, flip_below=flip_below)  # fmt: skip
    calibrate_folder(collect_inputs([frames]), out, cal, quiet=True)
    wall = time.perf_counter() - t0
    summary, rows = evaluate_points(labels, out)
    clips: dict[str, list] = {}
    for r in rows:
        clips.setdefault(str(r["clip"]), []).append(r)
    per_clip = {c: summarise(rs, (5, 10, 20)) for c, rs in sorted(clips.items())}
    run = json.loads((out / "summary.json").read_text())
    reasons = run.get("reasons", {})
    return {"name": name, "summary": summary, "per_clip": per_clip, "wall_s": wall, "reasons": reasons}


def _table(runs: list[dict], clips: list[str]) -> list[str]:
    head = "| clip | frames | model | " + " | ".join(METRICS) + " |"
    lines = [head, "|" + "---|" * (3 + len(METRICS))]
    for c in [*clips, "all"]:
        for r in runs:
            s = r["summary"] if c == "all" else r["per_clip"][c]
            cells = [f"{s[m]:.3f}" if s[m] == s[m] else "-" for m in METRICS]
            label = f"**{c}**" if c == "all" else c
            lines.append(f"| {label} | {s['frames']} | {r['name']} | " + " | ".join(cells) + " |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=REPO / "runs" / "data" / "real-kp32")
    ap.add_argument("--split", default="valid")
    ap.add_argument("--weights-keypoints", default=None, help="the model to measure (default: the embedded one)")
    ap.add_argument(
        "--baseline", action="append", default=[],
        help="NAME=REV_OR_FILE to run beside it (REV_OR_FILE+norefine: without the image refinement)",
    )  # fmt: skip
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--backend", default="auto", help="pitchcal calibrate --backend (auto, torch, onnx)")
    ap.add_argument("--precision", default="auto", help="pitchcal calibrate --precision (auto, fp32, int8)")
    ap.add_argument("--no-flip-test", action="store_true", help="pitchcal calibrate --no-flip-test")
    ap.add_argument("--flip-below", type=float, default=0.9, help="pitchcal calibrate --flip-below (1: every frame)")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the tables here")
    args = ap.parse_args()

    from pitchcal.datasets.kp32 import read_labels

    if not (args.data / args.split / "labels.jsonl").is_file():
        if not SHARED.is_dir():
            print(f"no data at {args.data} and no {SHARED} to make it from", file=sys.stderr)
            return 1
        _prepare(args.data)
    frames = args.data / args.split
    labels = read_labels(frames / "labels.jsonl")
    runs = []
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        specs = [("default", args.weights_keypoints)] + [tuple(b.split("=", 1)) for b in args.baseline]
        for name, spec in specs:
            refine = not (spec or "").endswith("+norefine")
            spec = None if spec is None else spec.removesuffix("+norefine")
            weights = None if spec is None else weights_from_spec(spec, tmp)
            r = _run(name, weights, frames, labels, tmp / f"cams_{name}", refine, args.backend, args.precision,
                     args.threads or None, not args.no_flip_test, args.flip_below)  # fmt: skip
            s = r["summary"]
            print(
                f"{name}: {s['frames']} frames, completeness {s['completeness']:.3f}, pck@5 {s['pck@5']:.3f}, "
                f"all@10 {s['all@10']:.3f}, median {s['median_px']:.2f} px; {r['wall_s'] / s['frames'] * 1e3:.0f} "
                f"ms/frame end to end; no camera: {r['reasons']}"
            )
            runs.append(r)
    clips = sorted(runs[0]["per_clip"])
    lines = _table(runs, clips)
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
