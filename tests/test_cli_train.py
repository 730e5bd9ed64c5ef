"""``pitchcal train`` from a newcomer's side: a run folder is never overwritten by accident, --max-steps and
--epochs cap a smoke run without a YAML, --no-progress prints progress lines, --device cuda without CUDA falls
back to the CPU, and a missing config is one line (issue 18)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from factories import TINY_TRAIN
from pitchcal.cli import app

TINY = dict(TINY_TRAIN, stages=[{"loss": "ce", "max_epochs": 5}], val_score_every=0, log_every=100)
"""2 steps per epoch, 5 epochs unless capped."""


def _config(tmp_path: Path) -> Path:
    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump(TINY))
    return p


def train(tmp_path: Path, *extra: str) -> tuple[int, str]:
    args = ["train", "keypoints", "--data", "synthetic", "--config", str(_config(tmp_path))]
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run"), "--no-progress", *extra])
    return res.exit_code, res.output


def history(tmp_path: Path) -> list[dict]:
    return [json.loads(x) for x in (tmp_path / "run" / "history.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_max_steps_caps_the_run_and_no_progress_prints_progress_lines(tmp_path: Path) -> None:
    code, out = train(tmp_path, "--max-steps", "1")
    assert code == 0, out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["steps"] == 1 and summary["epochs"] == 1
    assert len(history(tmp_path)) == 1
    assert "step 1 epoch 0" in out  # a progress line although log_every is 100 steps
    assert out.strip().splitlines()[-1].startswith("1 steps")


@pytest.mark.slow
def test_epochs_caps_the_run(tmp_path: Path) -> None:
    code, out = train(tmp_path, "--epochs", "2")
    assert code == 0, out
    assert [h["epoch"] for h in history(tmp_path)] == [0, 1]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["steps"] == 4


@pytest.mark.slow
def test_an_existing_run_is_refused_without_resume_or_overwrite(tmp_path: Path) -> None:
    code, out = train(tmp_path, "--max-steps", "1")
    assert code == 0, out
    best = (tmp_path / "run" / "best.safetensors").read_bytes()
    code, out = train(tmp_path, "--max-steps", "1")
    assert code == 2
    lines = out.strip().splitlines()
    assert (
        len(lines) == 1
        and lines[0].startswith("error: ")
        and "--resume" in lines[0]
        and "--overwrite" in lines[0]
    )
    assert len(history(tmp_path)) == 1 and (tmp_path / "run" / "best.safetensors").read_bytes() == best
    code, out = train(tmp_path, "--resume", "--max-steps", "3")  # continues: 2 more steps, 2 more epochs
    assert code == 0, out
    assert [h["step"] for h in history(tmp_path)] == [1, 3]
    code, out = train(tmp_path, "--overwrite", "--max-steps", "1")  # starts over: no appended history
    assert code == 0, out
    assert [h["step"] for h in history(tmp_path)] == [1]
    code, out = train(tmp_path, "--overwrite", "--resume")
    assert code == 2 and "at most one of --resume and --overwrite" in out


@pytest.mark.slow
def test_device_cuda_without_cuda_falls_back_to_the_cpu(tmp_path: Path) -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("this torch has CUDA")
    code, out = train(tmp_path, "--max-steps", "1", "--device", "cuda")
    assert code == 0, out
    assert "Traceback" not in out and "CUDA is not available" in out
    assert "device cpu" in (tmp_path / "run" / "train.log").read_text()


def test_missing_or_bad_config_is_one_line(tmp_path: Path) -> None:
    for cfg, needle in ((tmp_path / "nope.yaml", "no such file"), (tmp_path / "bad.yaml", "bad config")):
        if cfg.name == "bad.yaml":
            cfg.write_text("stages: [1, 2\n")
        res = CliRunner().invoke(
            app,
            ["train", "keypoints", "--data", "synthetic", "--config", str(cfg), "--out", str(tmp_path / "r")],
        )
        lines = res.output.strip().splitlines()
        assert res.exit_code == 2 and len(lines) == 1 and needle in lines[0], res.output
        assert not (tmp_path / "r").exists()
