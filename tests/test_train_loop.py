"""End to end training on tiny synthetic frames: overfitting, the run files, --resume, DDP under torchrun."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from factories import TINY_TRAIN
from pitchcal.models.checkpoint import load_model
from pitchcal.models.heads import KeypointModel, ModelConfig
from pitchcal.models.heatmaps import KeypointCodec
from pitchcal.train.data import SyntheticSource, to_sample
from pitchcal.train.loop import collate, config_from_dict, train
from pitchcal.train.losses import heatmap_loss
from pitchcal.train.runner import amp_enabled

TINY = TINY_TRAIN


def _three_frames() -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], KeypointCodec]:
    """Three synthetic 256x144 frames, their heatmap targets and the codec."""
    wh = (256, 144)
    src = SyntheticSource(0, wh, {"image_wh": list(wh)})
    batch = collate([to_sample(src.record(i)) for i in range(3)])
    codec = KeypointCodec()
    return batch, codec.encode(batch["keypoints"], wh, batch["keypoints_known"]), codec


def _fit(batch: dict[str, torch.Tensor], t: dict[str, torch.Tensor], steps: int, bf16: bool) -> tuple[KeypointModel, list[float]]:
    """``steps`` Adam steps of a w18_small (head 32) on the batch, one thread; the model and the losses."""
    torch.manual_seed(0)
    model = KeypointModel(ModelConfig(head_channels=32)).to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    x = batch["image"].contiguous(memory_format=torch.channels_last)
    losses = []
    for _ in range(steps):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = heatmap_loss("ce", model(x), t["heatmaps"], t["weights"])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    return model, losses


@pytest.fixture
def one_torch_thread():
    """torch on one thread for the test (the suite runs two workers on two cores), the previous count after."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.slow
def test_tiny_model_overfits_small_synthetic_frames(one_torch_thread) -> None:
    """w18_small at 256x144 learns 3 frames' keypoints to < 3 px (eval mode) in 100 steps, in the precision
    training picks on this CPU (:func:`pitchcal.train.runner.amp_enabled`: bf16 autocast only where the CPU has
    bf16 instructions; emulated, it took this test 290 s instead of 35)."""
    batch, t, codec = _three_frames()
    assert int(t["visible"].sum()) >= 15
    bf16 = amp_enabled(config_from_dict(TINY, "keypoints"), torch.device("cpu"))
    model, _ = _fit(batch, t, 100, bf16)
    model.eval()
    x = batch["image"].contiguous(memory_format=torch.channels_last)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        pred, conf = (torch.from_numpy(a) for a in codec.decode(model(x)))  # decoding is numpy
    err = (pred - batch["keypoints"]).norm(dim=-1)[t["visible"]]
    assert float(err.mean()) < 3.0, f"mean L2 {float(err.mean()):.2f} px"
    assert float(conf[t["visible"]].mean()) > float(conf[~t["visible"]].mean())


@pytest.mark.slow
def test_bf16_autocast_trains(one_torch_thread) -> None:
    """The bf16 autocast path (``amp: bf16``, and ``auto`` on CUDA or a CPU with bf16 instructions): finite
    losses, and a loss lower after three steps than at the first, where the CPU emulates it too."""
    batch, t, _ = _three_frames()
    _, losses = _fit(batch, t, 3, bf16=True)
    assert all(math.isfinite(v) for v in losses) and losses[-1] < losses[0]


@pytest.mark.slow
def test_train_writes_run_files_and_resumes(tmp_path: Path) -> None:
    cfg = config_from_dict(TINY, "keypoints")
    out = tmp_path / "run"
    s1 = train(cfg, "synthetic", out, progress=False)
    assert s1["epochs"] == 1 and s1["steps"] == 2
    for name in (
        "config.yaml",
        "last.safetensors",
        "best.safetensors",
        "state.pt",
        "history.jsonl",
        "summary.json",
    ):
        assert (out / name).is_file(), name
    model, codec, meta = load_model(out / "best.safetensors")
    assert meta["input_wh"] == [128, 72] and codec.stride == 2 and meta["config"]["stages"][0]["loss"] == "ce"
    more = dict(TINY, stages=[{"loss": "ce", "max_epochs": 2}])
    s2 = train(config_from_dict(more, "keypoints"), "synthetic", out, resume=True, progress=False)
    history = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    assert [h["epoch"] for h in history] == [0, 1] and s2["steps"] == 4
    assert "val_l2_mean" in history[-1] and "val_recall" in history[-1]
    assert 0.0 <= history[-1]["val_score"] <= 1.0 and "val_completeness" in history[-1]


@pytest.mark.slow
def test_line_training_both_paper_stages(tmp_path: Path) -> None:
    """The shipped line config's two stages (blob + AWL, then Gaussian + AWL + GMSE) on tiny frames."""
    import yaml

    shipped = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/default_lines.yaml").read_text())
    stages = [dict(s, max_epochs=1) for s in shipped["stages"]]
    assert [(s["target"], s["loss"]) for s in stages] == [("blob", "awl"), ("gaussian", "awl+gmse")]
    cfg = config_from_dict(dict(TINY, stages=stages, codec=shipped["codec"]), "lines")
    s = train(cfg, "synthetic", tmp_path / "lines", progress=False)
    assert s["steps"] == 4 and s["epochs"] == 2
    history = [json.loads(line) for line in (tmp_path / "lines" / "history.jsonl").read_text().splitlines()]
    assert [(h["stage"], h["target"], h["loss_name"]) for h in history] == [
        (0, "blob", "awl"),
        (1, "gaussian", "awl+gmse"),
    ]
    assert all(math.isfinite(h["train_loss"]) and math.isfinite(h["val_mse"]) for h in history)
    model, codec, meta = load_model(tmp_path / "lines" / "last.safetensors")
    assert codec.stride == 4 and model.config.task == "lines" and codec.target == "gaussian"
    assert meta["config"]["stages"][0]["target"] == "blob"


@pytest.mark.slow
def test_mixed_folder_and_synthetic_training_steps(tmp_path: Path) -> None:
    """``--data ROOT --data synthetic``: a few steps on a pitchcal-synth root mixed with synthetic frames."""
    from typer.testing import CliRunner

    from pitchcal.cli import app

    root = tmp_path / "sn"
    for split, n in (("train", 3), ("valid", 2)):
        res = CliRunner().invoke(
            app, ["synth", "--n", str(n), "--out", str(root / split), "--width", "128", "--height", "72"]
        )
        assert res.exit_code == 0, res.output
    config = tmp_path / "mixed.yaml"
    config.write_text(
        yaml_dump(dict(TINY, data=dict(TINY["data"], synthetic_fraction=0.5), val_score_every=0))
    )
    res = CliRunner().invoke(
        app,
        ["train", "keypoints", "--data", str(root), "--data", "synthetic", "--config", str(config)]
        + ["--out", str(tmp_path / "run"), "--no-progress"],
    )
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["steps"] == 3  # ceil(3 / 0.5) = 6 samples, batch 2
    history = [json.loads(line) for line in (tmp_path / "run" / "history.jsonl").read_text().splitlines()]
    assert "val_l2_mean" in history[0]  # validated on the root's valid/ (2 frames)
    assert "validation: " + str(root / "valid") in (tmp_path / "run" / "train.log").read_text()


def yaml_dump(d: dict) -> str:
    import yaml

    return yaml.safe_dump(d)


@pytest.mark.slow
def test_ddp_two_cpu_processes_gloo(tmp_path: Path) -> None:
    import yaml

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    exe = Path(sys.executable).with_name("pitchcal")
    if not exe.is_file():
        pytest.skip("pitchcal console script not installed next to the interpreter")
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        str(exe),
        "train",
        "keypoints",
        "--data",
        "synthetic",
        "--config",
        str(config),
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    # 4 frames per epoch, 2 processes, batch 2: one step each
    assert summary["steps"] == 1 and summary["frames_seen"] == 4
    assert len((out / "history.jsonl").read_text().splitlines()) == 1
    # only rank 0 reports: one summary line, never the other process's empty "0 steps ... best epoch None"
    summaries = [line for line in proc.stdout.splitlines() if " steps, " in line]
    assert len(summaries) == 1 and summaries[0].startswith("1 steps"), proc.stdout


@pytest.mark.slow
def test_camera_score_of_true_keypoints_is_high() -> None:
    """Validation's camera Score: exact keypoints of synthetic frames calibrate to cameras that score well."""
    import numpy as np

    pytest.importorskip("pitchcal.calibrate")
    from pitchcal.synth import render_frame
    from pitchcal.train.loop import camera_score

    frames = [render_frame(1000003, i) for i in range(4)]
    kp = np.stack([np.concatenate([f.keypoints, np.ones((57, 1))], axis=1) for f in frames])
    good = camera_score(kp, [f.annotation for f in frames])
    assert good["completeness"] == 1.0 and good["score"] > 0.7, good
    noisy = kp.copy()
    noisy[..., :2] += np.random.default_rng(0).normal(0, 25.0, size=noisy[..., :2].shape)
    assert camera_score(noisy, [f.annotation for f in frames])["score"] < good["score"]
