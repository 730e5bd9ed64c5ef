"""Issue 8 figures on synthetic sequences: jitter, Acc@5 and completeness per-frame vs stabilised, cut P/R.

    .venv/bin/python bench/video_stability.py --seeds 3 [--detector oracle|model] [--out /tmp/pitchcal-vstab]
        [--weights-keypoints F] [--threads 1] [--no-cache]

``oracle``: the true keypoints of each frame with detector-like noise (2 px, 15 % dropout, 3 % outliers)
calibrated by ``pitchcal.calibrate`` (no model needed). ``model``: the default ``Calibrator`` on the decoded
frames (1 torch thread by default; per-frame results are cached next to each sequence, keyed by the weights
file and the source of the per-frame pipeline, so a rerun only re-stabilises, and a new model or a changed
Calibrator is run afresh). Sequences use seeds 880001.. (never used in
training), rendered once under --out. Prints one line per seed and the totals (Acc@5 of the stabilised cameras
over all frames that have one, of the frames the per-frame calibration also solved, and of the filled frames).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from pitchcal._io import read_jsonl
from pitchcal.calibrate import calibrate
from pitchcal.evaluate import evaluate_camera
from pitchcal.evaluate.oracle import Perturbation, perturb
from pitchcal.synth.annotator import true_keypoints
from pitchcal.synth.sequence import SequenceConfig, read_sequence_truth, write_sequence
from pitchcal.video import (
    FrameCalibration,
    VideoConfig,
    cut_precision_recall,
    detect_cuts,
    frame_signature,
    iter_video,
    projected_jitter_px,
    stabilise,
    stabilise_checked,
)
from pitchcal.video.check import check_evidence


def oracle_results(cams, wh, seed: int) -> list[FrameCalibration]:
    p = Perturbation(noise_px=2.0, dropout=0.15, outliers=0.03, seed=seed)
    out = []
    for i, cam in enumerate(cams):
        kp2 = true_keypoints(cam, wh)
        kp = np.column_stack([kp2, np.where(np.isfinite(kp2[:, 0]), 1.0, np.nan)])
        kp, _ = perturb(kp, {}, wh, p, p.rng(str(i)))
        r = calibrate(kp, None, None, wh)
        out.append(FrameCalibration(i, r.camera, float(r.confidence), kp, None if r else str(r.reason.name)))
    return out


def _fingerprint(path) -> str:
    """Of the weights file, the shipped ONNX exports the default backend runs instead of it, and the per-frame
    pipeline's source (the Calibrator, decoding, calibration, image evidence, models): a cached result is reused
    only while all are unchanged."""
    import hashlib

    import pitchcal

    root = Path(pitchcal.__file__).parent
    p = Path(path) if path else root / "data" / "default_keypoints.safetensors"
    h = hashlib.sha256(p.read_bytes() if p.is_file() else b"missing")
    code = [root / n for n in ("camera.py", "pitch.py")]  # the codecs: models/heatmaps.py
    if not path:
        code += sorted((root / "data").glob("default_keypoints*.onnx"))
    for sub in ("calibrate", "evidence", "geometry", "models", "pipeline"):
        code += sorted((root / sub).rglob("*.py"))
    for f in code:
        if f.is_file():
            h.update(f.read_bytes())
    return h.hexdigest()[:12]


def model_results(
    video: Path, wh, weights_keypoints=None, weights_lines=None, cache: Path | None = None
) -> tuple[list[FrameCalibration], float]:
    """The default (or given) Calibrator on every frame; cached per weights file in ``cache`` (JSONL)."""
    if cache is not None and cache.exists():
        recs = read_jsonl(cache, bad_lines="raise")
        return [FrameCalibration.from_record(r) for r in recs], float("nan")
    from pitchcal.pipeline import Calibrator

    cal = Calibrator(weights_keypoints, weights_lines)
    frames = [img for _, _, img in iter_video(video)]
    t0 = time.perf_counter()
    out = []
    for k in range(0, len(frames), 8):
        for j, r in enumerate(cal.calibrate_batch(frames[k : k + 8])):
            out.append(FrameCalibration(k + j, r.camera, r.confidence, r.keypoints_used, r.reason))
    fps = len(frames) / (time.perf_counter() - t0)
    if cache is not None:
        from pitchcal._io import atomic_write

        atomic_write(cache, "".join(json.dumps(r.to_record()) + "\n" for r in out))
    return out, fps


def acc5(cam, ann, wh) -> float:
    return float(evaluate_camera(cam, ann, wh, (5.0,)).accuracy[0])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=880001)
    ap.add_argument("--detector", choices=["oracle", "model"], default="oracle")
    ap.add_argument("--out", type=Path, default=Path("/tmp/pitchcal-vstab"))
    ap.add_argument("--shots", type=int, default=4)
    ap.add_argument(
        "--weights-keypoints", default=None, help="model detector: keypoint weights (default embedded)"
    )
    ap.add_argument("--weights-lines", default=None, help="model detector: line weights")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the CPU is shared)")
    ap.add_argument("--no-image-check", action="store_true", help="stabilise without judging by the images")
    ap.add_argument(
        "--no-cache",
        action="store_true",
        help="run the model again (default: per-frame results are cached per weights file under --out)",
    )
    args = ap.parse_args()
    if args.detector == "model":
        import torch

        torch.set_num_threads(args.threads)
    fp = _fingerprint(args.weights_keypoints) if args.detector == "model" else ""
    cfg = SequenceConfig(shots=args.shots, shot_seconds=(2.0, 4.0))
    tot = {
        "j_raw": [],
        "j_smooth": [],
        "a_raw": [],
        "a_smooth": [],
        "comp_raw": [],
        "comp_smooth": [],
        "p": [],
        "r": [],
        "a_same": [],
        "a_filled": [],
        "n": [],
        "plaus_n": [],
        "plaus_c": [],
        "shots_ok": [],
        "shots_n": [],
        "scores_ok": [],
    }
    for s in range(args.first_seed, args.first_seed + args.seeds):
        d = args.out / str(s)
        if not (d / "sequence.json").exists():
            write_sequence(d, s, cfg)
        meta, cams = read_sequence_truth(d)
        wh = tuple(meta["image_wh"])
        sig_path = d / "signatures.npy"  # a function of the video: cached next to it
        if sig_path.exists():
            sigs = np.load(sig_path)
        else:
            sigs = np.array([frame_signature(img) for _, _, img in iter_video(d / "sequence.mp4")])
            np.save(sig_path, sigs)
        fps = float("nan")
        if args.detector == "oracle":
            res = oracle_results(cams, wh, s)
        else:
            cache = None if args.no_cache or args.weights_lines else d / f"results_model_{fp}.jsonl"
            res, fps = model_results(
                d / "sequence.mp4", wh, args.weights_keypoints, args.weights_lines, cache
            )
        checked = None
        if args.no_image_check:
            frames, shots = stabilise(res, sigs, wh, VideoConfig())
        else:  # as `pitchcal video` does: the check, with the smoother narrowed where it would step in
            evidence = [(i, check_evidence(img)) for i, _, img in iter_video(d / "sequence.mp4")]
            frames, shots, checked = stabilise_checked(res, sigs, wh, lambda wanted, ev=evidence: ev, VideoConfig())
        shot_of = np.zeros(len(cams), int)
        for k, st in enumerate(meta["cuts"]):
            shot_of[st:] = k + 1
        raw = [r.camera for r in res]
        smooth = [f.camera for f in frames]
        j_raw = projected_jitter_px(raw, cams, wh, list(shot_of))
        j_smooth = projected_jitter_px(smooth, cams, wh, list(shot_of))
        anns = [json.loads((d / "annotations" / f"{i:06d}.json").read_text()) for i in range(len(cams))]
        a_raw = [acc5(c, anns[i], wh) for i, c in enumerate(raw) if c is not None]
        a_smooth = [acc5(c, anns[i], wh) for i, c in enumerate(smooth) if c is not None]
        a_same = [
            acc5(smooth[i], anns[i], wh) for i, c in enumerate(raw) if c is not None and smooth[i] is not None
        ]
        a_filled = [acc5(f.camera, anns[i], wh) for i, f in enumerate(frames) if f.source == "filled"]
        # completeness inside the true shots that have at least one plausible per-frame camera
        plaus = VideoConfig().plausible_confidence
        in_plausible = [
            i
            for i in range(len(cams))
            if any(
                res[j].camera is not None and res[j].confidence >= plaus
                for j in range(len(cams))
                if shot_of[j] == shot_of[i]
            )
        ]
        comp_plaus = float(np.mean([smooth[i] is not None for i in in_plausible])) if in_plausible else 1.0
        low = sum(not sh.reliable for sh in shots)
        cuts = detect_cuts(sigs, raw, wh)
        p, r = cut_precision_recall(cuts, meta["cuts"], tolerance=1)
        # per true shot: stabilised vs per-frame Acc@5 on the frames where both have a camera
        shots_ok = shots_n = 0
        shot_acc: list[str] = []  # each shot's 'per-frame -> stabilised'
        for k in range(len(meta["cuts"]) + 1):
            idx = [i for i in range(len(cams)) if shot_of[i] == k and raw[i] is not None and smooth[i] is not None]
            if not idx:
                continue
            shots_n += 1
            per = np.mean([acc5(raw[i], anns[i], wh) for i in idx])
            stab = np.mean([acc5(smooth[i], anns[i], wh) for i in idx])
            shots_ok += stab >= per - 1e-9
            shot_acc.append(f"{per:.4f} -> {stab:.4f}")
        tot["shots_ok"].append(shots_ok)
        tot["shots_n"].append(shots_n)
        comp_raw = np.mean([c is not None for c in raw])
        comp_smooth = np.mean([c is not None for c in smooth])
        # the SoccerNet Score: completeness x the mean Acc@5 of the frames with a camera
        score_raw = comp_raw * (np.mean(a_raw) if a_raw else 0.0)
        score_smooth = comp_smooth * (np.mean(a_smooth) if a_smooth else 0.0)
        tot["scores_ok"].append(score_smooth >= score_raw)
        print(
            f"seed {s}: {len(cams)} frames, {len(meta['cuts'])} cuts (found {cuts} vs {meta['cuts']}: P {p:.2f} R {r:.2f}); "
            f"Score per-frame {score_raw:.4f} -> stabilised {score_smooth:.4f}; "
            f"jitter {j_raw:.2f} -> {j_smooth:.2f} px ({100 * (1 - j_smooth / j_raw):.0f} % less); "
            f"Acc@5 per-frame {np.mean(a_raw):.4f} (completeness {comp_raw:.3f}) -> stabilised {np.mean(a_smooth):.4f} "
            f"(same frames {np.mean(a_same):.3f}, filled {np.mean(a_filled) if a_filled else float('nan'):.3f} "
            f"on {len(a_filled)}, completeness {comp_smooth:.3f}, {comp_plaus:.3f} in the shots with a plausible "
            f"camera; low-agreement shots {low}; stabilised >= per-frame on {shots_ok}/{shots_n} shots "
            f"({', '.join(shot_acc)})"
            + (f"; image check {checked.to_dict()}" if checked is not None else "")
            + ")"
            + (f"; model {fps:.1f} frames/s" if args.detector == "model" else ""),
            flush=True,
        )
        for k, v in (("j_raw", j_raw), ("j_smooth", j_smooth), ("comp_raw", comp_raw), ("comp_smooth", comp_smooth),
                     ("p", p), ("r", r)):  # fmt: skip
            tot[k].append(v)
        tot["a_raw"] += a_raw
        tot["a_smooth"] += a_smooth
        tot["a_same"] += a_same
        tot["a_filled"] += a_filled
        tot["n"].append(len(cams))
        tot["plaus_n"].append(len(in_plausible))
        tot["plaus_c"].append(comp_plaus * len(in_plausible))
    jr, js = np.median(tot["j_raw"]), np.median(tot["j_smooth"])
    n = np.array(tot["n"])
    c_raw = float(np.sum(np.array(tot["comp_raw"]) * n) / n.sum())
    c_smooth = float(np.sum(np.array(tot["comp_smooth"]) * n) / n.sum())
    print(
        f"TOTAL ({args.detector}, {args.seeds} sequences, {n.sum()} frames): jitter median {jr:.2f} -> {js:.2f} px "
        f"({100 * (1 - js / jr):.0f} % less); Acc@5 per-frame {np.mean(tot['a_raw']):.3f} vs stabilised "
        f"{np.mean(tot['a_smooth']):.3f} (same frames {np.mean(tot['a_same']):.3f}, filled frames "
        f"{np.mean(tot['a_filled']) if tot['a_filled'] else float('nan'):.3f} on {len(tot['a_filled'])}); "
        f"completeness {c_raw:.3f} -> {c_smooth:.3f} ({sum(tot['plaus_c']) / max(sum(tot['plaus_n']), 1):.3f} in the "
        f"{sum(tot['plaus_n'])} frames of shots with a plausible camera); cuts precision {np.mean(tot['p']):.3f} recall {np.mean(tot['r']):.3f}; "
        f"stabilised Acc@5 >= per-frame on {sum(tot['shots_ok'])}/{sum(tot['shots_n'])} shots; stabilised Score >= "
        f"per-frame on {sum(tot['scores_ok'])}/{len(tot['scores_ok'])} sequences"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
