"""Quality of the annotation pipeline on the real dev set (issue 3's measurements).

Usage: ``.venv/bin/python bench/annotations_quality.py [--gt DIR] [--out bench/results/annotations.md]``

Consistency protocol (the issue's): per image, a least-squares homography of the ground-plane line-line points
(0-29 without the crossbar junctions 0, 1, 24, 25) when at least 5 exist and their mean residual is < 3 px;
the analytic conic points (source "line-conic" or "tangent", indices 30-33, 40, 41, 44-47, 51-54) are compared
with it. Also: images with two keypoints on one pixel, yield (points within the image +-3 px), images with >= 6.
The consistency is reported for the final output, without the homography gate (``conic_check=False``) and
with free ellipses instead of the joint circle fits (``joint_conics=False``), so each step's effect is visible.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from pitchcal._io import atomic_write, read_jsonl
from pitchcal.annotations import (
    CONIC_DERIVED_INDICES,
    SOURCE_LINE_CONIC,
    SOURCE_LINE_LINE,
    SOURCE_TANGENT,
    AnnotationError,
    Derived,
    derive,
    ground_line_line_indices,
    load_annotation,
)
from pitchcal.geometry.homography import apply, dlt
from pitchcal.geometry.homography_refine import prediction_std, refine_points
from pitchcal.pitch import SOCCERNET_PITCH

ROOT = Path(__file__).resolve().parents[1]
ANALYSIS_BEGIN, ANALYSIS_END = "<!-- analysis -->", "<!-- /analysis -->"


def lsq_homography(world: np.ndarray, image: np.ndarray) -> np.ndarray | None:
    """Least-squares (geometric error) homography of all the points: normalised DLT, then LM."""
    d = dlt(world, image)
    if d is None:
        return None
    return refine_points(d[0], world, image) if len(world) > 4 else d[0]


def consistency_errors(d: Derived) -> dict[int, float] | None:
    """Errors (px) of the analytic conic points against the line-line homography, or None if not measurable."""
    world = SOCCERNET_PITCH.keypoints[:, :2]
    ll = [i for i in ground_line_line_indices() if np.all(np.isfinite(d.keypoints[i]))]
    if len(ll) < 5:
        return None
    h = lsq_homography(world[ll], d.keypoints[ll])
    if h is None:
        return None
    m, _ = apply(h, world[ll])
    if not float(np.mean(np.linalg.norm(m - d.keypoints[ll], axis=1))) < 3.0:
        return None
    out = {}
    for i in CONIC_DERIVED_INDICES:
        if d.sources[i] in (SOURCE_LINE_CONIC, SOURCE_TANGENT) and np.all(np.isfinite(d.keypoints[i])):
            p, _ = apply(h, world[[i]])
            out[i] = float(np.linalg.norm(p[0] - d.keypoints[i]))
    return out


def piled(d: Derived, tol: float = 1.0) -> bool:
    k = d.keypoints[np.isfinite(d.keypoints[:, 0])]
    if len(k) < 2:
        return False
    dd = np.linalg.norm(k[:, None] - k[None], axis=-1)
    np.fill_diagonal(dd, np.inf)
    return bool(dd.min() < tol)


def reference_std(d: Derived) -> dict[int, float]:
    """Prediction std (px) of the protocol's line-line homography at each measured conic point."""
    world = SOCCERNET_PITCH.keypoints[:, :2]
    ll = [i for i in ground_line_line_indices() if np.all(np.isfinite(d.keypoints[i]))]
    h = lsq_homography(world[ll], d.keypoints[ll]) if len(ll) >= 5 else None
    if h is None:
        return {}
    idx = [i for i in CONIC_DERIVED_INDICES if d.sources[i] in (SOURCE_LINE_CONIC, SOURCE_TANGENT)]
    if not idx:
        return {}
    std = prediction_std(h, world[ll], d.keypoints[ll], world[idx])
    return dict(zip(idx, std.tolist(), strict=True))


def summarise(name: str, derived: list[Derived]) -> tuple[list[str], dict[str, float]]:
    errs: list[float] = []
    by_std: list[tuple[float, float]] = []
    per_idx: dict[int, list[float]] = {}
    measured = 0
    for d in derived:
        e = consistency_errors(d)
        if e is None:
            continue
        measured += 1
        rs = reference_std(d)
        for i, v in e.items():
            errs.append(v)
            per_idx.setdefault(i, []).append(v)
            by_std.append((rs.get(i, np.inf), v))
    a = np.array(errs)
    stats = {
        "images_measured": measured,
        "points": len(a),
        "median": float(np.median(a)) if len(a) else float("nan"),
        "p90": float(np.percentile(a, 90)) if len(a) else float("nan"),
        "share_gt10": float(np.mean(a > 10)) if len(a) else float("nan"),
        "share_gt20": float(np.mean(a > 20)) if len(a) else float("nan"),
    }
    lines = [
        f"### Consistency ({name})",
        "",
        f"images measured (>= 5 ground line-line points, mean residual < 3 px): {measured}",
        f"conic points: {len(a)}; median {stats['median']:.2f} px; p90 {stats['p90']:.2f} px; "
        f"> 10 px: {100 * stats['share_gt10']:.1f}%; > 20 px: {100 * stats['share_gt20']:.1f}%",
        "",
        "| idx | n | median px | > 10 px |",
        "|---|---|---|---|",
    ]
    for i in sorted(per_idx):
        v = np.array(per_idx[i])
        lines.append(f"| {i} | {len(v)} | {np.median(v):.2f} | {100 * np.mean(v > 10):.0f}% |")
    bs = np.array(by_std).reshape(-1, 2)
    lines += [
        "",
        "By the prediction std of the protocol's own line-line homography at the point (1 px click floor):",
        "",
        "| reference std | n | median px | > 10 px |",
        "|---|---|---|---|",
    ]
    for lo, hi in ((0, 2), (2, 4), (4, 8), (8, np.inf)):
        m = (bs[:, 0] >= lo) & (bs[:, 0] < hi)
        if m.any():
            v = bs[m, 1]
            lines.append(
                f"| [{lo}, {hi}) px | {m.sum()} | {np.median(v):.2f} | {100 * np.mean(v > 10):.0f}% |"
            )
    return lines, stats


def independent_cameras(derived: dict[str, Derived], dev: Path) -> tuple[list[str], dict[str, float]]:
    """Our points and the protocol homography against two independent published calibrations of the images.

    NBJW and PnLCalib estimated these cameras from the image pixels, not from our keypoints. Reference at a
    keypoint: the midpoint of their two projections where they agree to < 5 px, on images whose NBJW camera the
    official metric scores Acc@5 >= 0.8 against these annotations (per-image file shipped with the data). The
    label mirror (the metric forgives the 180 degree relabelling) is chosen per camera by our line-line points.
    """

    from pitchcal.camera import Camera

    per_img = dev / "nbjw_per_image.jsonl"
    if not per_img.exists():
        return [f"(no {per_img}: independent-camera check skipped)"], {}
    good = {r["id"] for r in read_jsonl(per_img, bad_lines="raise") if r.get("acc@5", 0) >= 0.8}
    world = SOCCERNET_PITCH.keypoints
    perm = SOCCERNET_PITCH.keypoint_permutation(-1.0, -1.0)
    per_src: dict[str, list[float]] = {}
    conic_rows: list[
        tuple[float, float, float]
    ] = []  # (protocol error, ours vs reference, protocol H vs ref)
    n_img = 0
    visible: list[tuple[int, int]] = []  # (keypoints NBJW's camera puts in the image +-3 px, ours)
    for pid, d in sorted(derived.items()):
        f_nbjw = dev / "nbjw" / f"camera_{pid}.json"
        if f_nbjw.exists():
            uv, front = Camera.from_json(f_nbjw.read_text()).project(world)
            w, h = d.image_wh
            vis = front & (uv[:, 0] >= -3) & (uv[:, 0] <= w + 2) & (uv[:, 1] >= -3) & (uv[:, 1] <= h + 2)
            visible.append((int(vis.sum()), d.n_keypoints))
        files = [dev / m / f"camera_{pid}.json" for m in ("nbjw", "pnlcalib")]
        if pid not in good or not all(f.exists() for f in files):
            continue
        ll = [i for i in range(30) if d.sources[i] == SOURCE_LINE_LINE]
        if len(ll) < 2:
            continue
        uvs = []
        for f in files:
            uv, front = Camera.from_json(f.read_text()).project(world)
            uv = np.where(front[:, None], uv, np.nan)
            err = [np.nanmedian(np.linalg.norm(u[ll] - d.keypoints[ll], axis=1)) for u in (uv, uv[perm])]
            uvs.append(uv if not err[1] < err[0] else uv[perm])
        agree = np.linalg.norm(uvs[0] - uvs[1], axis=1) < 5.0
        ref = 0.5 * (uvs[0] + uvs[1])
        n_img += 1
        for i in range(57):
            if d.sources[i] and agree[i]:
                per_src.setdefault(str(d.sources[i]), []).append(
                    float(np.linalg.norm(d.keypoints[i] - ref[i]))
                )
        e = consistency_errors(d)
        if e:
            llp = [i for i in ground_line_line_indices() if np.all(np.isfinite(d.keypoints[i]))]
            h = lsq_homography(world[llp, :2], d.keypoints[llp])
            for i, v in e.items():
                if agree[i] and h is not None:
                    p, _ = apply(h, world[[i], :2])
                    conic_rows.append(
                        (
                            v,
                            float(np.linalg.norm(d.keypoints[i] - ref[i])),
                            float(np.linalg.norm(p[0] - ref[i])),
                        )
                    )
    out = [
        f"### Independent cameras: {n_img} images (NBJW official per-image Acc@5 >= 0.8), points where NBJW and "
        "PnLCalib agree to < 5 px",
        "",
        "| source | n | median px | > 5 px | > 10 px |",
        "|---|---|---|---|---|",
    ]
    stats: dict[str, float] = {}
    if visible:
        v = np.array(visible)
        out[1:1] = [
            "",
            f"Yield ceiling: on the {len(v)} images with an NBJW camera, that camera puts {v[:, 0].mean():.2f} "
            f"keypoints per image in the image +-3 px; we derive {v[:, 1].mean():.2f} on the same images.",
        ]
    for src, v in sorted(per_src.items()):
        a = np.array(v)
        out.append(
            f"| {src} | {len(a)} | {np.median(a):.2f} | {100 * np.mean(a > 5):.1f}% | {100 * np.mean(a > 10):.1f}% |"
        )
    if conic_rows:
        c = np.array(conic_rows)
        stats = {"ours_median": float(np.median(c[:, 1])), "protocol_median": float(np.median(c[:, 2]))}
        out += [
            "",
            "The measured conic points of the consistency protocol on these images: distance to the reference of our",
            "point and of the protocol homography's prediction, by the protocol's error:",
            "",
            "| protocol error | n | ours vs ref: median | > 10 px | protocol H vs ref: median | > 10 px |",
            "|---|---|---|---|---|---|",
        ]
        for lo, hi in ((0, 3), (3, 10), (10, np.inf), (0, np.inf)):
            m = (c[:, 0] >= lo) & (c[:, 0] < hi)
            if m.any():
                out.append(
                    f"| [{lo}, {hi}) px | {m.sum()} | {np.median(c[m, 1]):.2f} | {100 * np.mean(c[m, 1] > 10):.0f}% | "
                    f"{np.median(c[m, 2]):.2f} | {100 * np.mean(c[m, 2] > 10):.0f}% |"
                )
    return out, stats


def synthetic_truth(
    n_cameras: int,
    noise_px: float,
    *,
    k1: tuple[float, float] | None = None,
    mislabel: bool = False,
    variants: dict[str, dict[str, bool]] | None = None,
) -> list[str]:
    """True errors on simulated annotations of real SN23 cameras (the annotator simulation, with click noise).

    ``k1``: (mean, std) of a radial distortion drawn per camera (clipped to [-0.15, 0.5]; None: pinhole).
    ``mislabel``: one present straight class of each annotation renamed to an absent one (an annotator's
    mislabel). ``variants``: derive() options compared with the defaults on the same annotations.
    """
    import dataclasses

    from pitchcal.camera import Camera
    from pitchcal.pitch import Marking
    from pitchcal.synth.annotator import simulate_annotation, true_keypoints

    path = ROOT.parent / "shared" / "data" / "broadcast-cameras-sn23.jsonl"
    if not path.exists():
        return [f"(no {path}: synthetic check skipped)"]
    rows = read_jsonl(path, bad_lines="raise")
    pick = np.random.default_rng(0).choice(len(rows), min(n_cameras, len(rows)), replace=False)
    straight = [m.value for m in Marking if not m.is_conic and not m.is_goal]
    runs = {"defaults": {}, **(variants or {})}
    per_src: dict[str, dict[str, list[float]]] = {r: {} for r in runs}
    n_out: dict[str, int] = dict.fromkeys(runs, 0)
    metric: list[float] = []
    n_img = 0
    rng = np.random.default_rng(1)
    for j, i in enumerate(pick):
        cam = Camera.from_dict(rows[i])
        if k1 is not None:
            dist = np.zeros(12)
            dist[0] = float(np.clip(rng.normal(*k1), -0.15, 0.5))
            cam = dataclasses.replace(cam, distortion=dist)
        ann = simulate_annotation(cam, rng=np.random.default_rng(j), noise_px=noise_px)
        if mislabel:
            present = [c for c in ann if c in straight]
            absent = [c for c in straight if c not in ann]
            if len(ann) < 6 or not present or not absent:
                continue
            a, b = present[rng.integers(len(present))], absent[rng.integers(len(absent))]
            ann = {(b if k == a else k): v for k, v in ann.items()}
        t = true_keypoints(cam)
        derived = {r: derive(ann, **kw) for r, kw in runs.items()}
        if any(d.remapped for d in derived.values()):
            continue
        n_img += 1
        for r, d in derived.items():
            for k in range(57):
                if d.sources[k] and np.isfinite(t[k, 0]):
                    e = float(np.linalg.norm(d.keypoints[k] - t[k]))
                    per_src[r].setdefault(str(d.sources[k]), []).append(e)
                elif d.sources[k]:
                    n_out[r] += 1
        e = consistency_errors(derived["defaults"])
        if e:
            metric.extend(e.values())
    what = "pinhole" if k1 is None else f"radial distortion k1 ~ N({k1[0]:g}, {k1[1]:g})"
    out = [
        f"### Synthetic truth: {n_img} simulated annotations of real SN23 cameras, {what}, {noise_px:g} px click noise"
        + (", one straight class mislabelled per image" if mislabel else ""),
        "",
    ]
    for r in runs:
        allv = np.concatenate([np.array(v) for v in per_src[r].values()])
        out.append(
            f"- {r}: keypoints per image {len(allv) / max(n_img, 1):.2f} (+{n_out[r]} just outside the margin in "
            f"truth); error vs the true projection: median {np.median(allv):.2f} px, > 5 px "
            f"{100 * np.mean(allv > 5):.1f}%, > 10 px {100 * np.mean(allv > 10):.1f}%, > 50 px {100 * np.mean(allv > 50):.1f}%"
        )
    if metric:
        out.append(
            f"- the issue's consistency measure on the same images (defaults): median {np.median(metric):.2f} px, "
            f"> 10 px {100 * np.mean(np.array(metric) > 10):.1f}% (it measures the protocol homography's own error too)"
        )
    out += ["", "| run | source | n | median px | > 5 px | > 10 px |", "|---|---|---|---|---|---|"]
    for r in runs:
        for src, v in sorted(per_src[r].items()):
            a = np.array(v)
            out.append(
                f"| {r} | {src} | {len(a)} | {np.median(a):.2f} | {100 * np.mean(a > 5):.1f}% | "
                f"{100 * np.mean(a > 10):.1f}% |"
            )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gt", type=Path, default=ROOT.parent / "shared" / "data" / "sn22-dev" / "gt")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "annotations.md")
    ap.add_argument(
        "--synthetic", type=int, default=300, help="simulated annotations of real cameras (0: none)"
    )
    args = ap.parse_args(argv)
    files = sorted(args.gt.glob("*.json"))
    if not files:
        print(f"no annotations under {args.gt}", file=sys.stderr)
        return 1
    final: list[Derived] = []
    by_id: dict[str, Derived] = {}
    raw: list[Derived] = []
    errors = 0
    t0 = time.perf_counter()
    for f in files:
        try:
            ann = load_annotation(f)
        except AnnotationError:
            errors += 1
            continue
        final.append(derive(ann))
        by_id[f.stem] = final[-1]
    t_final = time.perf_counter() - t0
    free: list[Derived] = []
    fused_ll: list[Derived] = []
    for f in files:
        try:
            ann = load_annotation(f)
        except AnnotationError:
            continue
        raw.append(derive(ann, conic_check=False))
        free.append(derive(ann, conic_check=False, joint_conics=False))
        fused_ll.append(derive(ann, fuse_line_line=True))
    n_in = np.array([d.n_keypoints for d in final])
    src = Counter(s for d in final for s in d.sources if s)
    pile = sum(piled(d) for d in final)
    out = [
        "# Annotation pipeline on sn22-dev (400 real annotations, 960x540, margin 3 px)",
        "",
        "Command: `.venv/bin/python bench/annotations_quality.py`",
        "",
        f"- files: {len(files)}, unreadable: {errors}, crashes: 0",
        f"- keypoints per image within the image +-3 px: mean {n_in.mean():.2f}, median {np.median(n_in):.0f}; "
        f"images with >= 6: {int(np.sum(n_in >= 6))}/{len(n_in)} (reference: mean 16.2, 397/400)",
        f"- by source: {dict(src)}",
        f"- images with two keypoints on one pixel (< 1 px): {pile} (reference: 18)",
        f"- remapped (left/right): {sum(d.remapped for d in final)}; reflected label sets repaired: "
        f"{sum(d.reflection == 'repaired' for d in final)}; inconsistent label sets (rejected): "
        f"{sum(d.reflection == 'inconsistent' for d in final)}",
        f"- images with < 4 ground points: {sum(_n_ground(d) < 4 for d in final)}",
        f"- time: {t_final:.1f} s for {len(final)} images ({len(final) / t_final:.1f} images/s, one process)",
        "",
    ]
    l1, s1 = summarise("final output", final)
    l2, _ = summarise("joint circle fits, no homography gate (conic_check=False)", raw)
    l3, _ = summarise("free Halir-Flusser ellipses, no gate (conic_check=False, joint_conics=False)", free)
    l4, _ = summarise(
        "line-line points fused with the annotation homography (fuse_line_line=True, not the default; the protocol "
        "homography then shares information with the conic points)",
        fused_ll,
    )
    out += l1 + [""] + l2 + [""] + l3 + [""] + l4 + [""]
    out += independent_cameras(by_id, args.gt.parent)[0] + [""]
    fusion = {"no conic fusion": {"fuse_conics": False}, "line-line fusion": {"fuse_line_line": True}}
    out += synthetic_truth(args.synthetic, 1.0, variants=fusion) + [""]
    out += synthetic_truth(args.synthetic, 1.0, k1=(0.06, 0.15), variants=fusion) + [""]
    out += synthetic_truth(
        args.synthetic, 1.0, mislabel=True, variants={"no outlier-class drop": {"drop_outlier_class": False}}
    ) + [""]
    ok = s1["median"] <= 3 and s1["share_gt10"] <= 0.10 and n_in.mean() >= 16.2
    out.append(
        f"Required (median <= 3 px, <= 10% beyond 10 px, mean yield >= 16.2): {'met' if ok else 'NOT met'}"
    )
    text = "\n".join(out) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    # a hand-written analysis between the markers survives re-runs (placed after the title)
    old = args.out.read_text() if args.out.exists() else ""
    a, b = old.find(ANALYSIS_BEGIN), old.find(ANALYSIS_END)
    if 0 <= a < b:
        title, rest = text.split("\n", 1)
        text = f"{title}\n\n{old[a : b + len(ANALYSIS_END)]}\n{rest}"
    atomic_write(args.out, text)
    return 0


def _n_ground(d: Derived) -> int:
    g = [i for i in range(57) if i not in (0, 1, 24, 25)]
    return int(np.sum(np.isfinite(d.keypoints[g, 0])))


if __name__ == "__main__":
    raise SystemExit(main())
