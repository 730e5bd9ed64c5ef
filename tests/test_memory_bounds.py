"""Memory stays bounded: a folder run and a video run hold a few inputs at a time, never all of them.

Each test runs the same job on a short and on a four times longer input and compares the peak of the memory
Python and numpy allocate (tracemalloc, which sees numpy's and OpenCV's arrays): keeping every decoded image
or frame would add at least their size (tens of MB here); streaming adds only the per-input records. The
full-size figures (a 4K video, 10,000 images, RSS) are in bench/memory_bounds.py and bench/results/memory.md.
"""

from __future__ import annotations

import tracemalloc
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from factories import broadcast_cameras


def peak_mb(job: Callable[[], object]) -> float:
    """The peak of the memory traced while ``job`` runs, above what was allocated when it started (MB)."""
    tracemalloc.start()
    try:
        base, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        job()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return (peak - base) / 1e6


def stand_in_onnx(path: Path, wh: tuple[int, int] = (480, 270)) -> Path:
    """An ONNX keypoint model with the shipped model's interface and metadata whose heatmaps are all background:
    every image goes through reading, resizing, the model and decoding, and ends as a recorded failure."""
    onnx = pytest.importorskip("onnx")
    import onnxruntime as ort
    from onnx import TensorProto, helper, numpy_helper

    from pitchcal.pipeline.networks import shipped_onnx

    shipped = shipped_onnx("keypoints")
    assert shipped is not None
    meta = ort.InferenceSession(str(shipped), providers=["CPUExecutionProvider"]).get_modelmeta()
    maps = np.zeros((1, 58, wh[1] // 2, wh[0] // 2), np.float32)
    maps[:, -1] = 1.0  # the background channel
    graph = helper.make_graph(
        [helper.make_node("ReduceMean", ["image"], ["m"], axes=[1, 2, 3], keepdims=1),
         helper.make_node("Mul", ["m", "zero"], ["z"]), helper.make_node("Add", ["z", "maps"], ["heatmaps"])],
        "stand_in",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["batch", 3, wh[1], wh[0]])],
        [helper.make_tensor_value_info("heatmaps", TensorProto.FLOAT, ["batch", *maps.shape[1:]])],
        [numpy_helper.from_array(np.zeros((1, 1, 1, 1), np.float32), "zero"), numpy_helper.from_array(maps, "maps")],
    )  # fmt: skip
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    helper.set_model_props(model, dict(meta.custom_metadata_map))
    onnx.save(model, str(path))
    return path


@pytest.mark.slow
def test_a_folder_run_holds_a_few_images_at_a_time(tmp_path: Path) -> None:
    from pitchcal import Calibrator
    from pitchcal.pipeline.folder import calibrate_folder

    rng = np.random.default_rng(0)
    src = tmp_path / "src.jpg"
    cv2.imwrite(str(src), rng.integers(0, 255, (720, 1280, 3), dtype=np.uint8))  # 2.8 MB decoded
    cal = Calibrator(
        weights_keypoints=stand_in_onnx(tmp_path / "m.onnx"), flip_test=False, refine_image=False
    )

    def run(n: int) -> dict:
        folder = tmp_path / f"in{n}"
        folder.mkdir()
        inputs = {}
        for i in range(n):
            (folder / f"{i:03d}.jpg").hardlink_to(src)
            inputs[f"{i:03d}"] = folder / f"{i:03d}.jpg"
        return calibrate_folder(inputs, tmp_path / f"out{n}", cal, quiet=True)

    run(4)  # warm: the model session, lazy imports
    # the peak reaches its plateau (two model batches in flight, each image decoded, resized and calibrated)
    # within a few dozen images: 12 images 66 MB, 24 64, 48 94, 96 94 (1280x720 JPEGs, batch 4)
    short, long = peak_mb(lambda: run(48)), peak_mb(lambda: run(144))
    summary = run(8)
    assert (
        summary["inputs"] == 8 and summary["not_found"] == 8
    )  # every image went through to a recorded reason
    # 96 more images held would be 270 MB more; the plateau itself is reached sooner or later by the threads'
    # timing (66 or 94 MB at 48 images), hence the margin
    assert long - short < 40.0 and long < 150.0, (short, long)


@pytest.mark.slow
def test_a_video_run_holds_a_few_frames_at_a_time(tmp_path: Path) -> None:
    from pitchcal.video import FrameCalibration, VideoWriter, process_video

    cams = broadcast_cameras()
    rng = np.random.default_rng(1)
    noise = rng.integers(0, 255, (360, 640, 3), dtype=np.uint8)

    def video(n: int) -> Path:
        path = tmp_path / f"v{n}.mp4"
        w = VideoWriter(path, 25.0, (640, 360))
        for i in range(n):
            w.write(np.roll(noise, 3 * i, axis=1))
        w.close()
        return path

    def detect(images: list[np.ndarray]) -> list[FrameCalibration]:
        return [FrameCalibration(0, cams[i % len(cams)].rescaled((im.shape[1], im.shape[0])), 0.9)
                for i, im in enumerate(images)]  # fmt: skip

    short_v, long_v = video(20), video(80)
    process_video(short_v, tmp_path / "warm", detect)
    short = peak_mb(lambda: process_video(short_v, tmp_path / "short", detect, overlay=True))
    long = peak_mb(lambda: process_video(long_v, tmp_path / "long", detect, overlay=True))
    assert (tmp_path / "long" / "cameras.jsonl").read_text().count("\n") == 80
    assert long - short < 15.0, (short, long)  # 60 more frames held would be 41 MB more (69 MB at 960 wide)


def test_the_heap_threshold_is_fixed_where_glibc_runs() -> None:
    """glibc's adaptive mmap threshold let a 4K video's resident memory grow ~10 MB a frame (bench/memory_bounds.py):
    every command fixes it (run.bound_heap), idempotently."""
    import platform

    from pitchcal.run import bound_heap

    glibc = platform.libc_ver()[0] == "glibc"
    assert bound_heap() is glibc and bound_heap() is glibc
