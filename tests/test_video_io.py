"""Video I/O on PyAV: frame counts from the data (not the header), cuts at byte offsets, timestamps, the writer."""

from __future__ import annotations

import json
import random

import av
import cv2
import numpy as np
import pytest

from _video_helpers import (
    WH,
    OracleDetector,
    gt_sequence,
    is_faststart,
    overstate_frame_count,
    per_frame_results,
    read_stamp,
    write_av_video,
    write_video,
)
from pitchcal.video import (
    VideoError,
    VideoReader,
    VideoWriter,
    check_with_evidence,
    check_with_images,
    h264_encoder,
    probe_video,
    process_video,
    stabilise,
)
from pitchcal.video.check import EvidenceStore, check_evidence

N = 20


@pytest.fixture(scope="module")
def sound_clip(tmp_path_factory):
    """A fast-start H.264 mp4 with interleaved sound (as broadcast clips are), its cameras and results."""
    cams, sid = gt_sequence(N // 2)
    path = write_av_video(tmp_path_factory.mktemp("av") / "clip.mp4", cams)
    return path, cams, per_frame_results(cams, seed=3, miss=0.1)


def _decode(path):
    reader = VideoReader(path)
    stamps = [read_stamp(img) for _, _, img in reader.frames()]
    return reader, stamps


def test_overstated_header_is_not_truncation(tmp_path, sound_clip):
    path, cams, res = sound_clip
    over = tmp_path / "over.mp4"
    over.write_bytes(path.read_bytes())
    overstate_frame_count(over, 12)
    assert probe_video(over).frame_count == N + 12  # what OpenCV's CAP_PROP_FRAME_COUNT said too
    reader, stamps = _decode(over)
    assert stamps == list(range(N)) and reader.damage is None
    summary = process_video(over, tmp_path / "out", OracleDetector(res))
    assert not summary.truncated and summary.error is None
    assert summary.frames_decoded == summary.frames_processed == N and summary.frames_header == N + 12


def test_cut_at_byte_offsets_keeps_the_intact_frames(tmp_path, sound_clip):
    """Cut anywhere: either the frames before the damage, each intact, with the damage reported, or (nothing
    locatable) a VideoError; never a damaged frame or another exception."""
    path, _, _ = sound_clip
    data = path.read_bytes()
    moov_end = data.find(b"mdat") + 4
    rng = random.Random(5)
    offsets = [1, 8, 100, moov_end - 50, moov_end + 4, len(data) - 1] + [rng.randrange(moov_end, len(data)) for _ in range(25)]
    cut = tmp_path / "cut.mp4"
    kept = []
    for off in offsets:
        cut.write_bytes(data[:off])
        try:
            reader, stamps = _decode(cut)
        except VideoError as e:
            assert "\n" not in str(e)
            kept.append(0)
            continue
        assert reader.truncated and stamps == list(range(reader.decoded)) and reader.decoded <= N, off
        kept.append(reader.decoded)
    assert kept[:3] == [0, 0, 0] and max(kept) >= N - 2 and len(set(kept)) >= 8


def test_cut_in_the_sound_between_frames_is_truncation(tmp_path, sound_clip):
    """A cut that leaves every video packet before it whole: FFmpeg's demuxer ends silently, the mdat box that
    runs past the end of the file says the file is cut."""
    path, _, _ = sound_clip
    data = path.read_bytes()
    with av.open(str(path)) as c:
        pk = [(p.pos, p.size) for p in c.demux(c.streams.video[0]) if p.size]
    cut_at = pk[N // 2][0]  # the first byte of a frame's data: everything before it is whole
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[:cut_at])
    reader, stamps = _decode(cut)
    assert reader.truncated and "cut short" in reader.damage and 0 < reader.decoded <= N // 2


def test_zero_bytes_random_bytes_and_no_video_stream(tmp_path):
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    noise = tmp_path / "noise.mp4"
    noise.write_bytes(np.random.default_rng(0).integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    sound = tmp_path / "sound.m4a"
    with av.open(str(sound), "w", format="mp4") as c:
        a = c.add_stream("aac", rate=48000)
        for k in range(20):
            f = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), format="fltp", layout="mono")
            f.sample_rate, f.pts = 48000, 1024 * k
            c.mux(a.encode(f))
        c.mux(a.encode(None))
    for p, why in ((empty, "empty"), (noise, "not a video"), (sound, "no video stream")):
        with pytest.raises(VideoError, match=why) as e:
            probe_video(p)
        assert "\n" not in str(e.value)


def test_variable_frame_rate_keeps_timestamps(tmp_path):
    times = [0.0, 0.04, 0.08, 0.2, 0.24, 0.52, 0.56]  # on the 25 fps grid, with gaps
    out = tmp_path / "vfr.mp4"
    w = VideoWriter(out, 25.0, (64, 48))
    for k, t in enumerate(times):
        w.write(np.full((48, 64, 3), 30 * k, np.uint8), timestamp_s=t)
    w.close()
    got = [(i, ts) for i, ts, _ in VideoReader(out).frames()]
    assert [i for i, _ in got] == list(range(len(times)))
    assert np.allclose([ts for _, ts in got], times, atol=1e-6)
    assert [i for i, _, _ in VideoReader(out).frames(every=3)] == [0, 3, 6]


@pytest.mark.parametrize("codec", ["default", "mpeg4"])
def test_writer_is_fast_start_and_odd_sizes_are_padded(tmp_path, monkeypatch, codec):
    if codec == "mpeg4":
        monkeypatch.setattr("pitchcal.video.io.h264_encoder", lambda: "mpeg4")
    out = tmp_path / "w.mp4"
    w = VideoWriter(out, 30000 / 1001, (65, 47))
    for k in range(9):
        w.write(np.full((47, 65, 3), 20 * k, np.uint8))
    w.close()
    info = probe_video(out)
    want = "mpeg4" if codec == "mpeg4" else ("h264" if h264_encoder() == "libx264" else "mpeg4")
    assert info.codec == want and (info.width, info.height) == (66, 48) and abs(info.fps - 29.97) < 0.01
    assert is_faststart(out) and not any(p.name.startswith(".") for p in tmp_path.iterdir())
    frames = [img for _, _, img in VideoReader(out).frames()]
    assert len(frames) == 9 and abs(float(frames[4][:47, :65].mean()) - 80) < 4


def test_libx264_is_in_the_wheel():
    # the PyAV wheels bundle an FFmpeg with libx264; a build without it falls back to mpeg4 (tested above)
    assert h264_encoder() == "libx264"


def test_video_is_decoded_once_without_overlay(tmp_path, monkeypatch, sound_clip):
    path, cams, res = sound_clip
    passes = []
    frames = VideoReader.frames

    def counting(self, every=1):
        passes.append(every)
        return frames(self, every)

    monkeypatch.setattr(VideoReader, "frames", counting)
    summary = process_video(path, tmp_path / "a", OracleDetector(res))
    assert passes == [1] and summary.image_check is not None and summary.image_check["checked"] > 0
    process_video(path, tmp_path / "b", OracleDetector(res), overlay=True)
    assert passes == [1, 1, 1]  # the overlay draws on the frames: its own pass


def test_a_video_run_calibrates_with_one_thread_per_opencv_call(tmp_path, sound_clip):
    path, _, res = sound_clip
    oracle = OracleDetector(res)
    seen: list[int] = []

    def detect(frames: list[np.ndarray]) -> list:
        seen.append(cv2.getNumThreads())
        return oracle(frames)

    before = cv2.getNumThreads()
    cv2.setNumThreads(2)  # whatever an earlier test left
    try:
        process_video(path, tmp_path / "o", detect)
        assert seen and set(seen) == {1} and cv2.getNumThreads() == 2
    finally:
        cv2.setNumThreads(before)


def test_kept_evidence_checks_as_the_images_do(tmp_path, sound_clip):
    path, cams, res = sound_clip
    stable, _ = stabilise(res, None, WH)
    images = [(i, img) for i, _, img in VideoReader(path).frames()]
    with EvidenceStore(tmp_path) as store:
        for i, img in images:  # a record made apart (as the pipeline's worker thread makes it) is the same
            ev = check_evidence(img)
            store.append(i, ev) if i % 2 else store.append_record(EvidenceStore.record(i, ev))
        assert store.count == N
        a = check_with_evidence(stable, res, store.items(), WH)
        again = [i for i, _ in store.items()]
        judged = frozenset(f.index for f in stable if f.camera is not None)
        only = check_with_evidence(stable, res, store.items(judged), WH)  # the others passed over: the same check
        some = list(store.items({1, N - 2}))
        whole = dict(store.items())
    b = check_with_images(stable, res, images, WH)
    assert a == b == only and again == list(range(N))
    assert [i for i, _ in some] == [1, N - 2]
    assert all(np.array_equal(ev.strength, whole[i].strength) and ev.threshold == whole[i].threshold for i, ev in some)
    assert not any(p.name.startswith(".evidence") for p in tmp_path.iterdir())


def test_a_cut_between_b_frames_keeps_only_the_frames_before_the_gap(tmp_path, sound_clip):
    """H.264 stores a reference frame before the B-frames shown ahead of it: cut right after such a frame's data,
    the decoder still gives that frame, but frames shown before it are missing (0, 2, 4 without 1 and 3). Only
    the frames before the first gap are kept, and the cut is reported."""
    import av

    path, _, _ = sound_clip
    with av.open(str(path)) as c:
        pk = [(p.pos, p.size, p.pts) for p in c.demux(c.streams.video[0]) if p.size and p.pos is not None]
    ahead = [k for k in range(len(pk) - 1) if pk[k][2] > min(p[2] for p in pk[k + 1 :])]
    if not ahead:
        pytest.skip("this encoder stores no frame ahead of one it shows earlier (no B-frames)")
    pos, size, _ = pk[ahead[0]]
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(path.read_bytes()[: pos + size])
    reader, stamps = _decode(cut)
    assert reader.truncated and stamps == list(range(reader.decoded)) and 0 < reader.decoded < N
    assert f"the {reader.decoded} frames before it are kept" in (reader.damage or "")


def test_plain_mp4_cut_is_one_clear_error(tmp_path):
    plain = write_video(tmp_path / "plain.mp4", [None] * 6)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(plain.read_bytes()[: plain.stat().st_size // 2])
    with pytest.raises(VideoError, match="no index"):
        process_video(cut, tmp_path / "out", OracleDetector([]))
    assert "no index" in json.loads((tmp_path / "out" / "summary.json").read_text())["error"]


def test_overlay_keeps_the_source_timestamps_of_a_variable_frame_rate(tmp_path):
    from pitchcal.video import FrameCalibration

    times = [0.0, 0.04, 0.12, 0.16, 0.2, 0.28, 0.36, 0.4, 0.48]
    src = tmp_path / "vfr.mp4"
    w = VideoWriter(src, 25.0, (96, 64))
    for k, t in enumerate(times):
        w.write(np.full((64, 96, 3), 25 * k, np.uint8), timestamp_s=t)
    w.close()

    def no_camera(imgs):
        return [FrameCalibration(-1, None, 0.0, None, "NONE") for _ in imgs]

    process_video(src, tmp_path / "out", no_camera, every=2, overlay=True)
    got = [ts for _, ts, _ in VideoReader(tmp_path / "out" / "overlay.mp4").frames()]
    assert np.allclose(got, times[::2], atol=1e-4)
    lines = [json.loads(x) for x in (tmp_path / "out" / "cameras.jsonl").read_text().splitlines()]
    assert np.allclose([x["timestamp"] for x in lines], times[::2], atol=1e-6)


@pytest.mark.parametrize("fmt", ["matroska", "mpegts", "avi"])
def test_other_containers_cut_short_keep_only_intact_frames(tmp_path, fmt):
    """Matroska and transport streams do not flag the part of a packet a cut leaves: the Segment's size and the
    whole 188-byte packets say the file was cut, and the last packet is not decoded."""
    path = tmp_path / f"v.{fmt}"
    with av.open(str(path), "w", format=fmt) as c:
        s = c.add_stream(h264_encoder(), rate=25)
        s.width, s.height, s.pix_fmt = 160, 96, "yuv420p"
        for i in range(24):
            img = np.random.default_rng(i).integers(0, 256, (96, 160, 3), dtype=np.uint8)
            c.mux(s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")))
        c.mux(s.encode(None))
    whole = VideoReader(path)
    frames = [img for _, _, img in whole.frames()]
    assert len(frames) == 24 and whole.damage is None
    data = path.read_bytes()
    rng = random.Random(2)
    cut = tmp_path / f"cut.{fmt}"
    kept = []
    for off in [rng.randrange(len(data) // 10, len(data) - 1) for _ in range(8)]:
        cut.write_bytes(data[:off])
        reader = VideoReader(cut)
        got = [img for _, _, img in reader.frames()]
        assert reader.truncated and all(np.array_equal(a, b) for a, b in zip(got, frames, strict=False)), off
        kept.append(len(got))
    assert max(kept) < 24 and len(set(kept)) > 3
