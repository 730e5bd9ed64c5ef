"""Oracle mode on real annotations (tests/data/oracle: 20 files of sn22-dev), the batch helpers and the CLI."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from factories import TESTS_DATA
from pitchcal.annotations import derive, load_annotation
from pitchcal.calibrate import FailReason, SolverConfig
from pitchcal.camera import Camera
from pitchcal.cli import app
from pitchcal.evaluate import oracle as oracle_mod
from pitchcal.evaluate.oracle import (
    FrameInput,
    Perturbation,
    calibrate_input,
    oracle_input,
    perturb,
    run_frame_safely,
)
from pitchcal.pitch import Marking

ORACLE = Path(__file__).parent / "data" / "oracle"
WH = (960, 540)
runner = CliRunner()


def oracle_files() -> list[Path]:
    files = sorted(ORACLE.glob("*.json"))
    assert len(files) == 20
    return files


@pytest.mark.slow
def test_oracle_score_on_real_annotations() -> None:
    """Pinned minimum scores of the oracle (measured: keypoints 0.76-0.80, with lines 0.94-0.97 on these 20
    frames, depending on the version of the annotation pipeline)."""
    evaluate = pytest.importorskip("pitchcal.evaluate")
    totals = {"keypoints": 0.0, "lines": 0.0}
    found = {"keypoints": 0, "lines": 0}
    for path in oracle_files():
        ann = load_annotation(path)
        with_lines = oracle_input(path.stem, ann, WH, True)
        for mode, inp in (("keypoints", replace(with_lines, lines={}, conics={})), ("lines", with_lines)):
            result, _, _ = calibrate_input(inp, SolverConfig(), Perturbation())
            if result.camera is not None:
                found[mode] += 1
                totals[mode] += float(
                    evaluate.evaluate_camera(result.camera, ann, WH, thresholds=(5,)).accuracy[0]
                )
    score = {k: v / 20 for k, v in totals.items()}  # = completeness x Acc@5
    assert found["keypoints"] >= 19 and found["lines"] >= 19
    assert score["keypoints"] >= 0.70, score
    assert score["lines"] >= 0.90, score
    assert score["lines"] > score["keypoints"] + 0.1


def test_perturbation_is_seeded_and_does_what_it_says() -> None:
    ann = load_annotation(oracle_files()[0])
    inp = oracle_input("x", ann, WH, True)
    p = Perturbation(noise_px=2.0, dropout=0.5, outliers=0.5, seed=3)
    a, ma = perturb(inp.keypoints, inp.lines, WH, p, p.rng("x"))
    b, _ = perturb(inp.keypoints, inp.lines, WH, p, p.rng("x"))
    c, _ = perturb(inp.keypoints, inp.lines, WH, p, p.rng("y"))
    assert np.array_equal(a, b, equal_nan=True) and not np.array_equal(a, c, equal_nan=True)
    present = np.isfinite(inp.keypoints[:, 0])
    assert np.isfinite(a[:, 0]).sum() < present.sum()  # dropout
    assert not np.isfinite(a[~present, 0]).any()  # nothing appears where nothing was
    m = next(iter(inp.lines))
    moved = np.linalg.norm(ma[m] - inp.lines[m], axis=1)
    assert 0 < moved.mean() < 6  # noise, not outliers, on line points


def test_unexpected_exceptions_become_results(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom() -> FrameInput:
        raise RuntimeError("kaput")

    out, res = run_frame_safely("f1", boom, SolverConfig(), Perturbation(), None)
    assert (
        res is None
        and out.reason == FailReason.UNEXPECTED.value
        and "RuntimeError: kaput" in (out.error or "")
    )

    def bad_input() -> FrameInput:
        raise ValueError("not an annotation")

    out, _ = run_frame_safely("f2", bad_input, SolverConfig(), Perturbation(), None)
    assert out.reason == FailReason.INVALID_INPUT.value

    inp = oracle_input("f3", load_annotation(oracle_files()[0]), WH, False)

    def failing_calibrate(*args: object) -> None:
        raise ZeroDivisionError("inside the engine")

    monkeypatch.setattr(oracle_mod, "calibrate", failing_calibrate)
    out, _ = run_frame_safely("f3", lambda: inp, SolverConfig(), Perturbation(), None)
    assert out.reason == FailReason.UNEXPECTED.value and "ZeroDivisionError" in (out.error or "")


def test_calibrate_annotations_cli(tmp_path: Path) -> None:
    src = tmp_path / "ann"
    src.mkdir()
    for p in oracle_files()[:3]:
        (src / p.name).write_text(p.read_text())
    (src / "99999.json").write_text("{not json")
    (src / "99998.json").write_text('{"Side line top": 3}')
    out = tmp_path / "out"
    out.mkdir()
    # a camera an earlier run wrote for a frame that now has none must not survive (the evaluator reads it)
    stale = out / "camera_99999.json"
    stale.write_text((TESTS_DATA / "cameras" / "nbjw_01610.json").read_text())
    res = runner.invoke(
        app,
        [
            "calibrate-annotations",
            "--annotations",
            str(src),
            "--out",
            str(out),
            "--lines",
            "--distortion",
            "k1",
        ],
    )
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 5 and summary["found"] == 3
    assert summary["not_found"] == {"invalid_input": 2}
    assert {e["id"] for e in summary["errors"]} == {"99999", "99998"}
    assert (
        summary["ms_per_frame"]["calibrate"]["median"] > 0 and summary["ms_per_frame"]["calibrate"]["p99"] > 0
    )
    for p in oracle_files()[:3]:
        d = json.loads((out / f"camera_{p.stem}.json").read_text())
        cam = Camera.from_dict(d)  # the evaluator's reader accepts the extra keys
        assert 0.0 < d["confidence"] <= 1.0
        h = np.array(d["homography"])
        assert np.allclose(h / h[2, 2], cam.homography() / cam.homography()[2, 2])
        assert d["principal_point"] == [480.0, 270.0] and d["radial_distortion"][0] != 0.0
    assert not list(out.glob(".*.tmp"))
    assert not stale.exists()
    frames = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert len(frames) == 5 and sum(f["found"] for f in frames) == 3
    assert {f["frame_id"]: f["reason"] for f in frames if not f["found"]} == {
        "99999": "invalid_input",
        "99998": "invalid_input",
    }


def test_calibrate_annotations_cli_options(tmp_path: Path) -> None:
    src = tmp_path / "ann"
    src.mkdir()
    for p in oracle_files()[:2]:
        (src / p.name).write_text(p.read_text())
    out = tmp_path / "out"
    args = ["calibrate-annotations", "--annotations", str(src), "--out", str(out), "--algorithm", "opencv",
            "--no-refine", "--noise", "1", "--dropout", "0.1", "--outliers", "0.05", "--seed", "7"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["options"]["algorithm"] == "opencv" and summary["options"]["refine"] is False
    assert summary["options"]["noise"] == 1.0 and summary["options"]["seed"] == 7
    first = sorted(out.glob("camera_*.json"))
    runner.invoke(app, args)
    assert [p.read_text() for p in sorted(out.glob("camera_*.json"))] == [p.read_text() for p in first]
    bad = runner.invoke(
        app, ["calibrate-annotations", "--annotations", str(src), "--out", str(out), "--algorithm", "x"]
    )
    assert bad.exit_code != 0


def test_calibrate_annotations_config_file_rejects_unknown_keys(tmp_path: Path) -> None:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("max_rmse: 3\n")
    res = runner.invoke(
        app,
        ["calibrate-annotations", "--annotations", str(ORACLE), "--out", str(tmp_path), "--config", str(cfg)],
    )
    assert res.exit_code == 2
    assert "max_rmse" in res.output and res.output.startswith("error: --config")  # one line, no traceback


def test_calibrate_keypoints_cli(tmp_path: Path) -> None:
    records = []
    for p in oracle_files()[:3]:
        rec = derive(load_annotation(p)).to_record(p.stem)
        records.append(json.dumps(rec))
    with_conf = json.loads(records[0])
    with_conf["id"] = "conf"
    with_conf["confidence"] = [0.9 if k is not None else None for k in with_conf["keypoints"]]
    records.append(json.dumps(with_conf))
    records.append('{"id": "broken", "keypoints": [1, 2]}')
    records.append("not json")
    jsonl = tmp_path / "kp.jsonl"
    jsonl.write_text("\n".join(records) + "\n")
    out = tmp_path / "out"
    res = runner.invoke(app, ["calibrate-keypoints", "--keypoints", str(jsonl), "--out", str(out)])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 6 and summary["found"] == 4
    assert summary["not_found"] == {"invalid_input": 2}
    assert (out / "camera_conf.json").exists()
    # the record's lines are used: with them the camera differs from the keypoints-only one
    out2 = tmp_path / "out2"
    runner.invoke(app, ["calibrate-keypoints", "--keypoints", str(jsonl), "--out", str(out2), "--no-lines"])
    stem = oracle_files()[0].stem
    assert (out / f"camera_{stem}.json").read_text() != (out2 / f"camera_{stem}.json").read_text()


def test_tune_without_optuna_is_a_clear_message(tmp_path: Path) -> None:
    try:
        import optuna  # noqa: F401

        pytest.skip("optuna is installed")
    except ImportError:
        pass
    res = runner.invoke(app, ["tune", "--annotations", str(ORACLE), "--out", str(tmp_path / "best.yaml")])
    assert res.exit_code == 2
    assert "optuna" in res.output.lower()


def test_help_texts() -> None:
    for cmd in ("calibrate-annotations", "calibrate-keypoints", "tune"):
        res = runner.invoke(app, [cmd, "--help"])
        assert res.exit_code == 0 and "--out" in res.output


def test_lines_input_uses_annotated_points() -> None:
    ann = load_annotation(oracle_files()[1])
    inp = oracle_input("x", ann, WH, True)
    assert inp.lines and all(isinstance(m, Marking) and not m.is_conic for m in inp.lines)
    assert all(m.is_conic for m in inp.conics)
    assert not oracle_input("x", ann, WH, False).lines


class _FakeTrial:
    """The two Optuna trial methods tune uses; returns the low end of each range."""

    def __init__(self) -> None:
        self.params: dict[str, float] = {}

    def suggest_int(self, name: str, low: int, high: int, step: int = 1) -> int:
        self.params[name] = low
        return low

    def suggest_float(self, name: str, low: float, high: float) -> float:
        self.params[name] = low
        return low


class _FakeStudy:
    def __init__(self) -> None:
        self.best_value = -1.0
        self.best_params: dict[str, float] = {}

    def optimize(self, objective, n_trials: int) -> None:  # noqa: ANN001
        for _ in range(n_trials):
            trial = _FakeTrial()
            value = objective(trial)
            if value > self.best_value:
                self.best_value, self.best_params = value, trial.params


def test_tune_writes_a_loadable_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The tune command end to end, with a stand-in for Optuna (an optional dependency)."""
    import sys
    import types

    from pitchcal.calibrate import load_solver_config

    fake = types.ModuleType("optuna")
    fake.create_study = lambda direction, sampler: _FakeStudy()  # type: ignore[attr-defined]
    fake.samplers = types.SimpleNamespace(TPESampler=lambda seed: None)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "optuna", fake)
    out = tmp_path / "best.yaml"
    res = runner.invoke(
        app, ["tune", "--annotations", str(ORACLE), "--out", str(out), "--trials", "1", "--limit", "3"]
    )
    assert res.exit_code == 0, res.output
    cfg = load_solver_config(out)
    assert cfg.max_rmse_px == 10 and cfg.prefer_all_px == 4 and cfg.refine_inlier_px == 5.0
    assert "best Score" in res.output


def test_oracle_score_reflects_the_config() -> None:
    frames = [
        (load_annotation(p), oracle_input(p.stem, load_annotation(p), WH, False)) for p in oracle_files()[:3]
    ]
    assert oracle_mod.oracle_score(frames, SolverConfig()) > 0.5
    assert oracle_mod.oracle_score(frames, SolverConfig(max_focal_px=50.0)) == 0.0


@pytest.mark.slow
def test_workers_give_the_same_cameras(tmp_path: Path) -> None:
    src = tmp_path / "ann"
    src.mkdir()
    for p in oracle_files()[:3]:
        (src / p.name).write_text(p.read_text())
    outs = []
    for workers in ("1", "2"):
        out = tmp_path / f"out{workers}"
        res = runner.invoke(
            app, ["calibrate-annotations", "--annotations", str(src), "--out", str(out), "--workers", workers]
        )
        assert res.exit_code == 0, res.output
        outs.append({p.name: p.read_text() for p in out.glob("camera_*.json")})
    assert len(outs[0]) == 3 and outs[0] == outs[1]
