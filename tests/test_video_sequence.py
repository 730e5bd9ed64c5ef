"""Synthetic sequences (ground truth for video) and the `pitchcal video` command end to end."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from _video_helpers import write_video
from pitchcal.cli import app
from pitchcal.synth.sequence import SequenceConfig, read_sequence_truth, sequence_cameras, write_sequence
from pitchcal.video import detect_cuts, frame_signature, iter_video

runner = CliRunner()
SMALL = SequenceConfig(image_wh=(320, 180), shots=3, shot_seconds=(0.32, 0.4), supersample=1)


def test_sequence_cameras_are_tripod_shots():
    shots = sequence_cameras(7, SequenceConfig(shots=3))
    assert [s.start for s in shots][1:] == [s.stop for s in shots][:-1]
    for s in shots:
        pos = np.array([c.position for c in s.cameras])
        assert np.ptp(pos, axis=0).max() == 0.0  # one centre per shot
        dist = np.array([c.distortion for c in s.cameras])
        assert np.ptp(dist, axis=0).max() == 0.0  # one lens per shot
        pan = np.unwrap(np.radians([c.pan_tilt_roll[0] for c in s.cameras]))
        f = np.log([c.fx for c in s.cameras])
        assert np.abs(np.diff(pan)).max() < np.radians(1.5)  # smooth: under 1.5 deg per frame at 25 fps
        assert np.abs(np.diff(f)).max() < 0.02
    # cuts change the camera
    assert all(
        np.linalg.norm(a.cameras[-1].position - b.cameras[0].position) > 1.0
        for a, b in zip(shots, shots[1:], strict=False)
    )
    again = sequence_cameras(7, SequenceConfig(shots=3))
    assert np.allclose(again[1].cameras[3].rotation, shots[1].cameras[3].rotation)  # reproducible


@pytest.mark.slow
def test_write_sequence_files(tmp_path):
    meta = write_sequence(tmp_path, 11, SMALL)
    n = meta["frames"]
    assert len(meta["cuts"]) == 2 and n == len(list((tmp_path / "cameras").glob("camera_*.json")))
    assert len(list((tmp_path / "annotations").glob("*.json"))) == n
    m2, cams = read_sequence_truth(tmp_path)
    assert m2 == json.loads((tmp_path / "sequence.json").read_text()) and len(cams) == n
    frames = list(iter_video(tmp_path / "sequence.mp4"))
    assert len(frames) == n and frames[0][2].shape == (180, 320, 3)
    # the rendered cuts are found from the images alone
    sig = np.array([frame_signature(f[2]) for f in frames])
    assert detect_cuts(sig, [None] * n, (320, 180)) == meta["cuts"]
    ann = json.loads((tmp_path / "annotations" / "000000.json").read_text())
    assert ann and all(isinstance(v, list) for v in ann.values())
    # the synthetic mp4 is fast-start: cut at 60 % it still decodes its complete frames, and the run says so
    from _video_helpers import is_faststart
    from pitchcal.video import FrameCalibration, process_video

    assert is_faststart(tmp_path / "sequence.mp4")
    data = (tmp_path / "sequence.mp4").read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(0.6 * len(data))])
    summary = process_video(
        cut, tmp_path / "run", lambda imgs: [FrameCalibration(-1, None, 0.0, None, "NONE")] * len(imgs)
    )
    k = summary.frames_processed
    assert summary.truncated and summary.frames_decoded == k and 0.3 * n < k < n
    kept = [json.loads(x) for x in (tmp_path / "run" / "cameras.jsonl").read_text().splitlines()]
    assert [x["index"] for x in kept] == list(range(k))
    for (_, _, a), (_, _, b) in zip(iter_video(cut), frames[:k], strict=True):
        assert np.array_equal(a, b)  # the kept frames are the real ones, not a damaged decode


@pytest.fixture(scope="module")
def tiny_keypoints(tmp_path_factory):
    torch = pytest.importorskip("torch")
    from pitchcal.models.checkpoint import save_weights
    from pitchcal.models.heads import ModelConfig, build_model
    from pitchcal.models.heatmaps import CodecConfig

    torch.manual_seed(1)
    kp = build_model(ModelConfig(task="keypoints", backbone="w18_small", head_channels=8))
    path = tmp_path_factory.mktemp("w") / "kp.safetensors"
    save_weights(
        path, kp, {"model": kp.config.to_dict(), "codec": CodecConfig().to_dict(), "input_wh": [96, 54]}
    )
    return path


def test_video_cli_no_pitch_in_view(tmp_path, tiny_keypoints):
    video = write_video(tmp_path / "crowd.mp4", [None] * 12)
    out = tmp_path / "out"
    r = runner.invoke(app, ["video", str(video), "--out", str(out), "--weights-keypoints", str(tiny_keypoints),
                            "--batch", "5", "--overlay"])  # fmt: skip
    assert r.exit_code == 0, r.output
    lines = [json.loads(x) for x in (out / "cameras.jsonl").read_text().splitlines()]
    assert len(lines) == 12 and all(x["camera"] is None and x["reason"] for x in lines)
    assert [x["index"] for x in lines] == list(range(12))
    s = json.loads((out / "summary.json").read_text())
    assert s["with_camera"] == 0 and sum(s["reasons"].values()) == 12
    cap = cv2.VideoCapture(str(out / "overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 12
    cap.release()


def test_video_cli_truncated_video(tmp_path, tiny_keypoints):
    from pitchcal.video import VideoReader

    video = write_video(tmp_path / "crowd.mp4", [None] * 16, faststart=True)
    data = video.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    reader = VideoReader(cut)
    n = sum(1 for _ in reader.frames())
    assert 0 < n < 16 and reader.truncated
    out = tmp_path / "out"
    r = runner.invoke(app, ["video", str(cut), "--out", str(out), "--weights-keypoints", str(tiny_keypoints)])
    assert r.exit_code == 3, r.output
    assert "truncated" in r.output
    lines = [json.loads(x) for x in (out / "cameras.jsonl").read_text().splitlines()]
    assert [x["index"] for x in lines] == list(range(n))
    s = json.loads((out / "summary.json").read_text())
    assert s["truncated"] is True and s["frames_decoded"] == n
    # the same cut of an mp4 with its index at the end: a clear error, exit 1, no cameras
    plain = write_video(tmp_path / "plain.mp4", [None] * 16)
    cut2 = tmp_path / "cut2.mp4"
    cut2.write_bytes(plain.read_bytes()[: int(plain.stat().st_size * 0.6)])
    r = runner.invoke(app, ["video", str(cut2), "--out", str(tmp_path / "o2"), "--weights-keypoints", str(tiny_keypoints)])  # fmt: skip
    assert r.exit_code == 1 and "no index" in r.output
    assert not (tmp_path / "o2" / "cameras.jsonl").exists()


def test_video_cli_errors(tmp_path, tiny_keypoints):
    bad = tmp_path / "x.mp4"
    bad.write_text("not a video")
    r = runner.invoke(
        app, ["video", str(bad), "--out", str(tmp_path / "o"), "--weights-keypoints", str(tiny_keypoints)]
    )
    assert r.exit_code == 1 and "cannot open video" in r.output
    r = runner.invoke(
        app, ["video", str(bad), "--out", str(tmp_path / "o2"), "--weights-keypoints", str(tmp_path / "no")]
    )
    assert r.exit_code == 1 and "not found" in r.output


def _video_cli(video, out, weights):
    r = runner.invoke(app, ["video", str(video), "--out", str(out), "--weights-keypoints", str(weights)])
    assert "Traceback" not in r.output and (r.exception is None or isinstance(r.exception, SystemExit)), r.output
    return r


def _lines(output):
    """The output's lines but the progress bar's."""
    return [x for x in output.splitlines() if x.strip() and "frames/s" not in x]


def test_video_cli_overstated_header_exits_0_without_warning(tmp_path, tiny_keypoints):
    from _video_helpers import overstate_frame_count, write_av_video

    video = write_av_video(tmp_path / "over.mp4", [None] * 10)
    overstate_frame_count(video, 7)  # the header (OpenCV's count) says 17
    r = _video_cli(video, tmp_path / "out", tiny_keypoints)
    assert r.exit_code == 0 and "warning" not in r.output, r.output
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["truncated"] is False and s["error"] is None and s["frames_decoded"] == 10 and s["frames_header"] == 17


def test_video_cli_cut_at_random_offsets_exits_3_or_1(tmp_path, tiny_keypoints):
    import random

    from _video_helpers import write_av_video

    data = write_av_video(tmp_path / "v.mp4", [None] * 10).read_bytes()
    rng = random.Random(29)
    codes = []
    for k, off in enumerate([200] + [rng.randrange(1, len(data)) for _ in range(3)]):
        cut = tmp_path / f"cut{k}.mp4"
        cut.write_bytes(data[:off])
        r = _video_cli(cut, tmp_path / f"o{k}", tiny_keypoints)
        codes.append(r.exit_code)
        lines = _lines(r.output)
        if r.exit_code == 1:
            assert len(lines) == 1 and lines[0].startswith("error: "), r.output
        else:
            assert r.exit_code == 3 and "truncated" in r.output, r.output
            kept = (tmp_path / f"o{k}" / "cameras.jsonl").read_text().splitlines()
            assert len(kept) == json.loads((tmp_path / f"o{k}" / "summary.json").read_text())["frames_decoded"] > 0
    assert codes[0] == 1 and 3 in codes


def test_video_cli_empty_noise_and_sound_only_are_one_line_errors(tmp_path, tiny_keypoints):
    import av

    (tmp_path / "empty.mp4").write_bytes(b"")
    (tmp_path / "noise.mp4").write_bytes(np.random.default_rng(1).integers(0, 256, 20_000, dtype=np.uint8).tobytes())
    with av.open(str(tmp_path / "sound.m4a"), "w", format="mp4") as c:
        a = c.add_stream("aac", rate=48000)
        for k in range(10):
            f = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), format="fltp", layout="mono")
            f.sample_rate, f.pts = 48000, 1024 * k
            c.mux(a.encode(f))
        c.mux(a.encode(None))
    for name, why in (("empty.mp4", "empty"), ("noise.mp4", "not a video"), ("sound.m4a", "no video stream")):
        r = _video_cli(tmp_path / name, tmp_path / f"o-{name}", tiny_keypoints)
        lines = _lines(r.output)
        assert r.exit_code == 1 and len(lines) == 1 and lines[0].startswith("error: ") and why in lines[0], r.output
