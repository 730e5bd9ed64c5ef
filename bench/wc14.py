"""WorldCup 2014 frames -> cameras -> IoU_part / IoU_whole (and the SoccerNet metric where annotations exist),
with and without the marking-pixel image refinement and the lens distortion.

    .venv/bin/python bench/wc14.py [--data ../shared/data/wc14-trainval] [--limit N] [--annotations DIR]
        [--threads N] [--markdown bench/results/wc14.md] [--cameras-out DIR]

Rows (all through the public API, the embedded default model):

- ``default``: ``pitchcal.Calibrator().calibrate_many`` on the images, what ``pitchcal calibrate`` runs (flip test,
  the line head as a second opinion, image refinement, the solver's k1).
- the four ablation rows: the *same* model pass's keypoints (``ImageResult.keypoints``) given to
  ``Calibrator.calibrate_keypoints`` without lines, with ``refine_image`` on or off and the solver's
  ``distortion`` ``k1`` or ``none`` (the image refinement still moves k1 near the solver's value, prior 0.05).
  One model pass, so the rows differ only in the solver.

IoU_part / IoU_whole (:mod:`pitchcal.evaluate.homography_iou`) use each camera's pinhole homography (a homography
cannot hold the distortion), means and medians over the frames with a camera; ``complete`` is that share.
``IoU_whole image``: the image-space whole IoU of KpSFR's code, which NBJW's WC14 script uses
(:func:`~pitchcal.evaluate.homography_iou.iou_whole_image`).
``k1 != 0``: share of cameras with |k1| > 1e-4; ``|k1| med``: median |k1|. With ``--annotations DIR`` (SoccerNet
``<id>.json`` line annotations of the same frames) the SoccerNet Score at 960x540 is added (``pitchcal
evaluate``'s metric); ``wc14-trainval`` has none.

Data: ``../shared/data/wc14-trainval`` (Homayounfar et al., research data: measure and tune only; its README).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pitchcal import Camera

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402

DATA = REPO.parent / "shared" / "data" / "wc14-trainval"
ABLATIONS = (("refine", "k1"), ("refine", "none"), ("no refine", "k1"), ("no refine", "none"))


@dataclass
class Row:
    name: str
    cameras: dict[str, Camera | None]
    seconds: float


def _frames(data: Path, limit: int | None) -> list[tuple[str, Path, Path]]:
    from pitchcal.evaluate.homography_iou import find_truth

    truth = find_truth(data / "homographies")
    out = [
        (i, data / "images" / f"{i}.jpg", f)
        for i, f in truth.items()
        if (data / "images" / f"{i}.jpg").is_file()
    ]
    return out[:limit] if limit else out


def run_rows(frames: list[tuple[str, Path, Path]], cameras_out: Path | None = None) -> list[Row]:
    """The default pipeline on the images (its cameras written to ``cameras_out`` as ``camera_<id>.json``), then
    the ablations on its keypoints."""
    import pitchcal
    from pitchcal.calibrate import SolverConfig

    ids, paths = [f[0] for f in frames], [str(f[1]) for f in frames]
    cal = pitchcal.Calibrator()
    t0 = time.perf_counter()
    results = list(cal.calibrate_many(paths, batch=4, ids=ids))
    rows = [
        Row(
            "default (images, lines, refine, k1)", {r.id: r.camera for r in results}, time.perf_counter() - t0
        )
    ]
    print(f"default: {len(results)} frames in {rows[0].seconds:.0f} s", file=sys.stderr)
    if cameras_out is not None:
        cameras_out.mkdir(parents=True, exist_ok=True)
        for r in results:
            if r.camera is not None:
                r.camera.to_json(cameras_out / f"camera_{r.id}.json")
    for refine, dist in ABLATIONS:
        abl = pitchcal.Calibrator(solver=SolverConfig(distortion=dist), refine_image=refine == "refine")
        t0 = time.perf_counter()
        cams: dict[str, Camera | None] = {}
        for r, p in zip(results, paths, strict=True):
            if r.keypoints is None:
                cams[r.id] = None
                continue
            cams[r.id] = abl.calibrate_keypoints(p, r.keypoints, id=r.id).camera
        rows.append(Row(f"keypoints, {refine}, distortion={dist}", cams, time.perf_counter() - t0))
        print(f"{rows[-1].name}: {rows[-1].seconds:.0f} s", file=sys.stderr)
    return rows


def iou_figures(row: Row, frames: list[tuple[str, Path, Path]]) -> dict[str, float]:
    from pitchcal.evaluate.homography_iou import (
        homography_ious,
        iou_whole_image,
        read_homography,
        template_H_image_from_camera,
    )

    pred, gt, k1, focal = [], [], [], []
    for fid, _, gt_file in frames:
        cam = row.cameras.get(fid)
        h = template_H_image_from_camera(cam) if cam is not None else None
        if cam is None or h is None:
            continue
        pred.append(h)
        gt.append(read_homography(gt_file))
        k1.append(abs(float(cam.distortion[0])))
        focal.append(float(cam.fx))
    if not pred:
        return {"complete": 0.0}
    part, whole = homography_ious(np.stack(pred), np.stack(gt))
    whole_img = iou_whole_image(np.stack(pred), np.stack(gt))
    k = np.array(k1)
    return {
        "complete": len(pred) / len(frames),
        "part_mean": float(np.nanmean(part)),
        "part_median": float(np.nanmedian(part)),
        "whole_mean": float(np.nanmean(whole)),
        "whole_median": float(np.nanmedian(whole)),
        "image_mean": float(np.nanmean(whole_img)),
        "image_median": float(np.nanmedian(whole_img)),
        "k1_nonzero": float(np.mean(k > 1e-4)),
        "k1_median": float(np.median(k)),
        "focal_median": float(np.median(focal)),
    }


def soccernet_score(row: Row, annotations: Path) -> float | None:
    """The SoccerNet Score of the row's cameras (rescaled to 960x540) against ``annotations``."""
    from pitchcal.evaluate import evaluate_folder

    with tempfile.TemporaryDirectory() as tmp:
        for fid, cam in row.cameras.items():
            if cam is not None:
                cam.rescaled((960, 540)).to_json(Path(tmp) / f"camera_{fid}.json")
        summary, _ = evaluate_folder(annotations, tmp, (960, 540))
    return summary.score


def table(rows: list[Row], frames: list[tuple[str, Path, Path]], annotations: Path | None) -> list[str]:
    sn = " SoccerNet Score |" if annotations is not None else ""
    lines = [
        f"| run | complete | IoU_part mean | IoU_part median | IoU_whole mean | IoU_whole median | "
        f"IoU_whole image mean | IoU_whole image median | k1 != 0 | \\|k1\\| med | f med (px) |{sn} s |",
        "|---|" + "---:|" * (11 + (annotations is not None)),
    ]
    for row in rows:
        f = iou_figures(row, frames)
        if "part_mean" not in f:
            lines.append(f"| {row.name} | 0 |" + " |" * 8 + f"{' |' if sn else ''} {row.seconds:.0f} |")
            continue
        keys = (
            "complete",
            "part_mean",
            "part_median",
            "whole_mean",
            "whole_median",
            "image_mean",
            "image_median",
        )
        cells = [f"{f[k]:.3f}" for k in keys]
        cells += [f"{f['k1_nonzero']:.2f}", f"{f['k1_median']:.3f}", f"{f['focal_median']:.0f}"]
        if annotations is not None:
            score = soccernet_score(row, annotations)
            cells.append("" if score is None else f"{score:.4f}")
        lines.append(f"| {row.name} | " + " | ".join(cells) + f" | {row.seconds:.0f} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--limit", type=int, default=None, help="only the first N frames (natural order)")
    ap.add_argument("--annotations", type=Path, default=None, help="SoccerNet <id>.json of the same frames")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the table here")
    ap.add_argument(
        "--cameras-out", type=Path, default=None, help="write the default row's camera JSONs here"
    )
    args = ap.parse_args()
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
        os.environ.setdefault("PITCHCAL_THREADS", str(args.threads))
    frames = _frames(args.data, args.limit)
    rows = run_rows(frames, args.cameras_out)
    lines = [
        f"WC14 train/val frames: {len(frames)} of {args.data.name} (1280x720), the embedded default model, "
        f"`bench/wc14.py{' --limit ' + str(args.limit) if args.limit else ''}`.",
        "",
        *table(rows, frames, args.annotations),
    ]
    emit(lines, args.markdown)


if __name__ == "__main__":
    main()
