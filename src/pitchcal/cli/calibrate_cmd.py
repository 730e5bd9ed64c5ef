"""``pitchcal calibrate-annotations``, ``calibrate-keypoints`` and ``tune``: thin wrappers over
:mod:`pitchcal.calibrate` and :mod:`pitchcal.evaluate.oracle`."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Any

import typer

from pitchcal.cli.app import app, fail, hold_output
from pitchcal.run import map_with_progress


class Algorithm(str, Enum):
    opencv = "opencv"
    multiplane = "multiplane"
    voter = "voter"
    iterative_voter = "iterative_voter"


class Distortion(str, Enum):
    none = "none"
    k1 = "k1"
    k1k2 = "k1k2"


def _solver_config(
    config_file: Path | None, algorithm: Algorithm | None, refine: bool | None, distortion: Distortion | None
) -> Any:
    """The SolverConfig: defaults, then the config file, then the flags that were given.

    A missing, unreadable or invalid config file ends the command with one line (exit 2)."""
    import yaml

    from pitchcal.calibrate import SolverConfig, load_solver_config

    if config_file is not None and not config_file.is_file():
        fail(f"--config {config_file}: no such file")
    try:
        cfg = load_solver_config(config_file) if config_file is not None else SolverConfig()
    except (OSError, UnicodeDecodeError, ValueError, TypeError, yaml.YAMLError) as e:
        detail = " ".join(str(e).split())
        fail(f"--config {config_file}: not a valid SolverConfig file: {detail}")
    overrides: dict[str, Any] = {}
    if algorithm is not None:
        overrides["algorithm"] = algorithm.value
    if refine is not None:
        overrides["refine"] = refine
    if distortion is not None:
        overrides["distortion"] = distortion.value
    return cfg.with_overrides(overrides)


def _print_summary(summary: dict[str, Any], out: Path) -> None:
    from rich.console import Console

    ms = summary["ms_per_frame"]["calibrate_cpu"]
    tot = summary["ms_per_frame"]["total_cpu"]
    c = Console(stderr=False)
    c.print(
        f"found {summary['found']}/{summary['frames']} cameras; not found: {summary['not_found'] or 'none'}"
    )
    if ms["median"] is not None:
        c.print(
            f"CPU ms/frame, calibration: median {ms['median']:.1f}, p99 {ms['p99']:.1f}; "
            f"whole frame (load, derive, calibrate, write): median {tot['median']:.1f}, p99 {tot['p99']:.1f}"
        )
    c.print(f"wrote {out}/camera_<id>.json, {out}/summary.json and {out}/frames.jsonl")


def _annotation_files(annotations: Path) -> list[Path]:
    """The ``<id>.json`` annotations of a folder; a missing folder or one without any ends the command (exit 2)."""
    if not annotations.is_dir():
        fail(
            f"--annotations {annotations}: no such folder (expected a folder of SoccerNet <id>.json annotations)"
        )
    files = sorted(
        p for p in annotations.glob("*.json")
        if not p.name.startswith(("camera_", ".")) and p.name not in ("summary.json", "per_match_info.json")
    )  # fmt: skip
    if not files:
        fail(f"--annotations {annotations}: no <id>.json annotation files in this folder")
    return files


_ALGO_HELP = "Calibration strategy (default: the config's, iterative_voter)."
_REFINE_HELP = "Joint least-squares refinement over keypoints, lines and conics (default: on)."
_DIST_HELP = "Radial distortion estimated by the refinement (default: k1)."
_CONFIG_HELP = "YAML/JSON file of SolverConfig fields (unknown keys are an error); flags override it."


@app.command("calibrate-annotations")
def calibrate_annotations(
    annotations: Path = typer.Option(..., "--annotations", help="Folder of SoccerNet <id>.json annotations."),
    out: Path = typer.Option(..., "--out", help="Output folder for camera_<id>.json and summary.json."),
    algorithm: Algorithm | None = typer.Option(None, "--algorithm", help=_ALGO_HELP),
    refine: bool | None = typer.Option(None, "--refine/--no-refine", help=_REFINE_HELP),
    distortion: Distortion | None = typer.Option(None, "--distortion", help=_DIST_HELP),
    lines: bool = typer.Option(False, "--lines", help="Also feed the annotated line and conic points."),
    noise: float = typer.Option(
        0.0, "--noise", min=0.0, help="Detector simulation: Gaussian noise sigma (px)."
    ),
    dropout: float = typer.Option(
        0.0, "--dropout", min=0.0, max=1.0, help="Detector simulation: keypoint dropout probability."
    ),
    outliers: float = typer.Option(
        0.0, "--outliers", min=0.0, max=1.0, help="Detector simulation: keypoint outlier probability."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the detector simulation."),
    workers: int = typer.Option(1, "--workers", min=1, help="Worker processes."),
    width: int = typer.Option(960, "--width", help="Image width (px)."),
    height: int = typer.Option(540, "--height", help="Image height (px)."),
    config_file: Path | None = typer.Option(None, "--config", help=_CONFIG_HELP),
) -> None:
    """Oracle mode: calibrate from annotation-derived keypoints (confidence 1), optionally with the annotated
    lines and conics, optionally perturbed like a detector. A bad file never stops the batch."""
    from pitchcal.evaluate.oracle import OracleTask, Perturbation, run_oracle_task, summarise, write_summary

    files = _annotation_files(annotations)
    cfg = _solver_config(config_file, algorithm, refine, distortion)
    hold_output(out)
    pert = Perturbation(noise, dropout, outliers, seed)
    tasks = [OracleTask(p, (width, height), lines, cfg, pert, out) for p in files]
    outcomes = map_with_progress(run_oracle_task, tasks, workers, "calibrating")
    options = {
        "annotations": str(annotations), "algorithm": cfg.algorithm, "refine": cfg.refine,
        "distortion": cfg.distortion, "lines": lines, "noise": noise, "dropout": dropout, "outliers": outliers,
        "seed": seed, "workers": workers, "image_wh": [width, height],
    }  # fmt: skip
    summary = summarise(outcomes, options)
    write_summary(out, summary, outcomes)
    _print_summary(summary, out)


@app.command("calibrate-keypoints")
def calibrate_keypoints(
    keypoints: Path = typer.Option(..., "--keypoints", help="Keypoints JSONL (pitchcal keypoints schema)."),
    out: Path = typer.Option(..., "--out", help="Output folder for camera_<id>.json and summary.json."),
    algorithm: Algorithm | None = typer.Option(None, "--algorithm", help=_ALGO_HELP),
    refine: bool | None = typer.Option(None, "--refine/--no-refine", help=_REFINE_HELP),
    distortion: Distortion | None = typer.Option(None, "--distortion", help=_DIST_HELP),
    lines: bool = typer.Option(True, "--lines/--no-lines", help="Use the records' line segments."),
    workers: int = typer.Option(1, "--workers", min=1, help="Worker processes."),
    width: int = typer.Option(960, "--width", help="Image width (px)."),
    height: int = typer.Option(540, "--height", help="Image height (px)."),
    config_file: Path | None = typer.Option(None, "--config", help=_CONFIG_HELP),
) -> None:
    """Calibrate from any detector's keypoints: one JSONL record per frame (``id``, ``keypoints`` 57 x [x, y]
    or null, optional ``lines`` 23 segments and ``confidence`` 57 floats). A bad record never stops the run."""
    from pitchcal.evaluate.oracle import keypoint_tasks, run_keypoint_task, summarise, write_summary

    if not keypoints.is_file():
        fail(f"--keypoints {keypoints}: no such file (expected a keypoints JSONL, one record per frame)")
    cfg = _solver_config(config_file, algorithm, refine, distortion)
    try:
        tasks = keypoint_tasks(keypoints, (width, height), lines, cfg, out)
    except OSError as e:
        fail(f"--keypoints {keypoints}: cannot read it: {e}")
    if not tasks:
        fail(f"--keypoints {keypoints} is empty (expected a keypoints JSONL, one record per frame)")
    hold_output(out)
    outcomes = map_with_progress(run_keypoint_task, tasks, workers, "calibrating")
    options = {
        "keypoints": str(keypoints), "algorithm": cfg.algorithm, "refine": cfg.refine,
        "distortion": cfg.distortion, "lines": lines, "workers": workers, "image_wh": [width, height],
    }  # fmt: skip
    summary = summarise(outcomes, options)
    write_summary(out, summary, outcomes)
    _print_summary(summary, out)


@app.command("tune")
def tune(
    annotations: Path = typer.Option(
        ..., "--annotations", help="Validation folder of <id>.json annotations."
    ),
    out: Path = typer.Option(..., "--out", help="Where to write the best SolverConfig (YAML)."),
    trials: int = typer.Option(50, "--trials", min=1, help="Optuna trials."),
    limit: int = typer.Option(0, "--limit", min=0, help="Use only the first N annotations (0 = all)."),
    lines: bool = typer.Option(False, "--lines", help="Tune the oracle with lines and conics."),
    seed: int = typer.Option(123, "--seed", help="Seed of the TPE sampler (the paper: 123)."),
    config_file: Path | None = typer.Option(None, "--config", help=_CONFIG_HELP),
) -> None:
    r"""Tune SolverConfig thresholds with Optuna (TPE) on the oracle Score of a validation set (needs the
    optional dependency: pip install optuna, or pip install 'pitchcal\[tune]')."""
    try:
        import optuna
    except ImportError:
        typer.echo(
            "pitchcal tune needs Optuna, which is not installed: pip install optuna (or 'pitchcal[tune]')"
        )
        raise typer.Exit(code=2) from None
    from pitchcal.annotations import load_annotation
    from pitchcal.evaluate.oracle import oracle_input, oracle_score

    base = _solver_config(config_file, None, None, None)
    files = _annotation_files(annotations)
    if limit:
        files = files[:limit]
    frames = []
    for p in files:
        try:
            ann = load_annotation(p)
            frames.append((ann, oracle_input(p.stem, ann, (960, 540), lines)))
        except ValueError as exc:
            typer.echo(f"skipping {p.name}: {exc}")

    scale_key = "refine_loss_scale_lines_px" if lines else "refine_loss_scale_px"

    def objective(trial: Any) -> float:
        cfg = base.with_overrides(
            {
                "max_rmse_px": trial.suggest_int("max_rmse_px", 10, 70, step=4),
                "prefer_all_px": trial.suggest_int("prefer_all_px", 4, 16, step=2),
                scale_key: trial.suggest_float(scale_key, 1.0, 10.0),
                "refine_inlier_px": trial.suggest_float("refine_inlier_px", 5.0, 30.0),
            }
        )
        return oracle_score(frames, cfg)

    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=seed))
    study.optimize(objective, n_trials=trials)
    best = dict(study.best_params)
    import yaml

    from pitchcal._io import atomic_write

    atomic_write(out, yaml.safe_dump(best))
    typer.echo(f"best Score {study.best_value:.4f} with {json.dumps(best)}; wrote {out}")
