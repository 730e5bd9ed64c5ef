"""The run layer: ordered pipelines, the calibration pool, --workers and --engine ray give the files of a plain run."""

from __future__ import annotations

import json
import math
import threading
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from factories import every_detector
from pitchcal.run import EngineError, ordered_map

runner = CliRunner()


def test_ordered_map_keeps_the_order_and_overlaps() -> None:
    seen: list[int] = []

    def slow(i: int) -> int:
        time.sleep(0.05 if i % 2 == 0 else 0.0)  # later items finish first
        seen.append(threading.get_ident())
        return i * i

    assert list(ordered_map(slow, range(8), 3)) == [i * i for i in range(8)]
    assert len(set(seen)) > 1
    main = threading.get_ident()
    seen.clear()
    assert list(ordered_map(slow, range(3), 1)) == [0, 1, 4] and set(seen) == {main}  # 1: the plain map


def test_ordered_map_pulls_its_input_lazily_and_raises_in_order() -> None:
    pulled: list[int] = []

    def items():
        for i in range(100):
            pulled.append(i)
            yield i

    it = ordered_map(lambda i: i, items(), 2)
    assert next(it) == 0 and len(pulled) <= 3
    it.close()

    def boom(i: int) -> int:
        if i == 2:
            raise ValueError("two")
        return i

    got = []
    with pytest.raises(ValueError, match="two"):
        for r in ordered_map(boom, range(5), 3):
            got.append(r)
    assert got == [0, 1]


def test_rate_progress_counts_advances_and_calls_and_shows_its_fields(capsys) -> None:
    from pitchcal.run import rate_progress

    with rate_progress("train", "steps", quiet=True, total=3, fields={"loss": ".3f"}) as bar:
        task = bar._progress.tasks[0]
        assert math.isnan(task.fields["loss"]) and task.total == 3
        bar.advance()
        time.sleep(0.01)
        bar.advance(2, loss=0.25)
        assert task.completed == 3 and task.fields["loss"] == 0.25 and task.total == 3
        assert 0 < task.fields["rate"] < 3 / 0.01  # from the bar's start, not from the first advance
    with rate_progress("calibrate", quiet=True) as bar:
        task = bar._progress.tasks[0]
        bar(5, 10)  # a resumed run: 5 were done before
        time.sleep(0.02)
        bar(7)
        assert task.completed == 7 and task.total == 10  # None keeps the total
        assert 0 < task.fields["rate"] <= 2 / 0.02  # the 5 done before are not in the rate
    assert capsys.readouterr().out == ""


def test_track_progress_counts_each_item_after_its_loop_body(monkeypatch) -> None:
    from pitchcal import run

    counted: list[int] = []
    advance = run.ProgressBar.advance

    def counting(self, n=1, **fields):
        counted.append(len(seen))
        advance(self, n, **fields)

    monkeypatch.setattr(run.ProgressBar, "advance", counting)
    seen: list[int] = []
    for x in run.track_progress([1, 2, 3], "importing", quiet=True):
        if x == 2:
            continue  # counted all the same
        seen.append(x)
    assert seen == [1, 3] and counted == [1, 1, 2]  # each item counted after its body ran


def _blas_threads() -> list[int]:
    from threadpoolctl import threadpool_info

    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_one_thread_per_call_runs_opencv_and_the_blas_in_the_calling_thread_and_restores_them() -> None:
    import scipy.linalg  # noqa: F401 - both BLAS libraries loaded (numpy's and scipy's)

    from pitchcal import run

    before_cv = cv2.getNumThreads()
    cv2.setNumThreads(2)
    before_blas = _blas_threads()
    try:
        with run.one_thread_per_call():
            assert cv2.getNumThreads() == 1 and _blas_threads() and set(_blas_threads()) == {1}
        assert cv2.getNumThreads() == 2 and _blas_threads() == before_blas
        with pytest.raises(KeyError), run.one_thread_per_call():
            raise KeyError("a run that fails")
        assert cv2.getNumThreads() == 2 and _blas_threads() == before_blas
    finally:
        cv2.setNumThreads(before_cv)


def test_one_thread_per_call_reaches_the_blas_of_a_scipy_imported_during_the_run() -> None:
    """Where SciPy is not imported yet when a run starts (the Calibrator imports it in the background), its BLAS
    is limited too, once imported (threadpoolctl's limits reach only the libraries loaded when they are made)."""
    import subprocess
    import sys

    code = (
        "import threading, sys\n"
        "from threadpoolctl import threadpool_info\n"
        "from pitchcal import run\n"
        "assert 'scipy' not in sys.modules\n"
        "with run.one_thread_per_call():\n"
        "    import scipy.optimize\n"
        "    for t in threading.enumerate():\n"
        "        if t.name == 'pitchcal-blas-limit': t.join()\n"
        "    inside = sorted({lib['num_threads'] for lib in threadpool_info() if lib['user_api'] == 'blas'})\n"
        "print(inside, len([lib for lib in threadpool_info() if lib['user_api'] == 'blas']))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    threads, libraries = out.stdout.split("] ")
    assert threads == "[1" and int(libraries) >= 2  # numpy's BLAS and SciPy's


torch = pytest.importorskip("torch")

from pitchcal.cli import app  # noqa: E402
from pitchcal.pipeline import Calibrator, WeightsError  # noqa: E402
from pitchcal.synth.annotator import true_keypoints  # noqa: E402


@pytest.fixture(scope="module")
def tiny_kp(tmp_path_factory) -> Path:
    from pitchcal.models.checkpoint import save_weights
    from pitchcal.models.heads import ModelConfig, build_model
    from pitchcal.models.heatmaps import CodecConfig

    torch.manual_seed(0)
    kp = build_model(ModelConfig(task="keypoints", backbone="w18_small", head_channels=8))
    path = tmp_path_factory.mktemp("w") / "kp.safetensors"
    meta = {"model": kp.config.to_dict(), "codec": CodecConfig().to_dict(), "input_wh": [96, 54]}
    save_weights(path, kp, meta, dtype=torch.float16)
    return path


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> tuple[Path, dict]:
    """Six synthetic frames on disk (one unreadable file among them) and their true cameras by pixels."""
    from pitchcal.synth import render_frame

    d = tmp_path_factory.mktemp("frames")
    truth = {}
    for i in range(6):
        f = render_frame(31337, i)
        cv2.imwrite(str(d / f"f{i}.png"), f.image)
        truth[f"f{i}"] = (cv2.imread(str(d / f"f{i}.png")), f.camera)
    (d / "broken.jpg").write_bytes(b"\xff\xd8 not a jpeg")
    return d, truth


@pytest.fixture
def oracle(frames):
    """Every Calibrator detects the true keypoints of each frame (found by its pixels), in the model's thread."""
    truth = frames[1]

    def detect(self, imgs):
        out = []
        for im in imgs:
            cam = next(c for a, c in truth.values() if a.shape == im.shape and np.array_equal(a, im))
            kp = true_keypoints(cam, (im.shape[1], im.shape[0]))
            out.append(np.column_stack([kp, np.where(np.isfinite(kp[:, 0]), 0.9, 0.0)]))
        return np.array(out), None

    with every_detector(detect):
        yield


def _outputs(out: Path) -> tuple[list[dict], dict[str, str]]:
    """results.jsonl without the timings, and every other file but summary.json, by name."""
    recs = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    for r in recs:
        r.pop("timings")
    files = {p.name: p.read_bytes().hex() for p in sorted(out.iterdir()) if p.name not in ("results.jsonl", "summary.json")}
    return recs, files


def test_calibrate_workers_write_the_files_of_one_worker(tmp_path, tiny_kp, frames, oracle):
    d, _ = frames
    base = ["calibrate", str(d), "--weights-keypoints", str(tiny_kp), "--batch", "2", "--size", "960x540"]
    r1 = runner.invoke(app, [*base, "--out", str(tmp_path / "w1")])
    assert r1.exit_code == 0, r1.output
    r3 = runner.invoke(app, [*base, "--out", str(tmp_path / "w3"), "--workers", "2"])
    assert r3.exit_code == 0, r3.output
    one, three = _outputs(tmp_path / "w1"), _outputs(tmp_path / "w3")
    assert sum(r["found"] for r in one[0]) >= 5  # real cameras, refined against the frames' markings
    assert any(r.get("image_refinement") for r in one[0])
    assert one == three
    s = json.loads((tmp_path / "w3" / "summary.json").read_text())
    assert s["inputs"] == 7 and s["reasons"] == {"UNREADABLE_IMAGE": 1}


def test_a_folder_run_calibrates_with_one_thread_per_opencv_and_blas_call(tmp_path, tiny_kp, frames, oracle, monkeypatch):
    import scipy.linalg  # noqa: F401 - loaded before the run: its BLAS limited at once (else by a thread, soon after)

    from pitchcal.pipeline.solver import FrameSolver

    seen: list[tuple[int, list[int]]] = []
    solve = FrameSolver.solve

    def recording(self, *args):
        seen.append((cv2.getNumThreads(), _blas_threads()))
        return solve(self, *args)

    monkeypatch.setattr(FrameSolver, "solve", recording)
    before = cv2.getNumThreads()
    cv2.setNumThreads(2)  # whatever an earlier test left
    try:
        r = runner.invoke(app, ["calibrate", str(frames[0]), "--weights-keypoints", str(tiny_kp), "--batch", "2",
                                "--out", str(tmp_path / "o")])  # fmt: skip
        assert r.exit_code == 0, r.output
        assert len(seen) == 6 and all(cv == 1 and set(blas) == {1} for cv, blas in seen)
        assert cv2.getNumThreads() == 2
    finally:
        cv2.setNumThreads(before)


@pytest.mark.parametrize("model_threads", [2, 1])
def test_one_worker_pipelines_chunks_with_the_results_of_one_after_the_other(
    tiny_kp, frames, oracle, monkeypatch, model_threads
):
    """On 2 CPUs: 2-thread model passes take turns, 1-thread passes run two at once, in the pipeline's threads,
    which also make each image's marking evidence; every calibration runs in the calling thread, the flip test's
    mirrored passes in a thread of their own. Either way the results are those of one chunk after the other."""
    import pitchcal.pipeline.calibrator
    import pitchcal.run
    from pitchcal.pipeline.detector import Detector
    from pitchcal.pipeline.folder import calibrate_chunks
    from pitchcal.pipeline.solver import FrameSolver

    monkeypatch.setattr(pitchcal.run, "usable_cpus", lambda: 2)
    cal = Calibrator(tiny_kp, threads=model_threads)
    passes = 3 - model_threads
    assert cal.detector.concurrent_passes == passes
    paths = sorted(frames[0].glob("f*.png"))
    chunks = [[(p.stem, p)] for p in paths]
    plain = [cal.calibrate_batch([p], ids=[p.stem]) for p in paths]  # one chunk after the other
    seen: dict[str, set[str]] = {"solve": set(), "direct": set(), "mirrored": set(), "evidence": set()}

    def recording(kind: str, fn):
        def wrapped(*args):
            seen[kind].add(threading.current_thread().name)
            return fn(*args)

        return wrapped

    monkeypatch.setattr(FrameSolver, "solve", recording("solve", FrameSolver.solve))
    monkeypatch.setattr(pitchcal.pipeline.calibrator, "frame_evidence",
                        recording("evidence", pitchcal.pipeline.calibrator.frame_evidence))  # fmt: skip
    monkeypatch.setattr(Detector, "detect_direct", recording("direct", Detector.detect_direct))
    monkeypatch.setattr(Detector, "detect_mirrored", recording("mirrored", Detector.detect_mirrored))
    piped = list(calibrate_chunks(cal, chunks, 1))
    assert seen["solve"] == {threading.current_thread().name}
    assert 1 <= len(seen["direct"]) <= passes and all(n.startswith("pitchcal-stage") for n in seen["direct"])
    assert all(n.startswith("pitchcal-aside") for n in seen["mirrored"])  # test_adaptive_flip.py has some
    assert seen["evidence"] and all(n.startswith("pitchcal-stage") for n in seen["evidence"])
    assert [[r.id for r in c] for c in piped] == [[p.stem] for p in paths]
    for a, b in zip(plain, piped, strict=True):
        assert a[0].reason == b[0].reason and a[0].confidence == b[0].confidence
        assert a[0].mirrored == b[0].mirrored
        assert (a[0].camera is None) == (b[0].camera is None)
        if a[0].camera is not None:
            assert a[0].camera.to_dict() == b[0].camera.to_dict()


def test_calibrate_batch_leaves_the_marking_evidence_to_the_image_refinement(tiny_kp, frames, monkeypatch) -> None:
    """Only the model half that another thread calibrates (``detect_batch``) makes the evidence beside the pass;
    ``calibrate_batch`` (one thread, or worker processes with a solve pool) leaves it to the refinement."""
    import pitchcal.pipeline.calibrator

    made: list[str] = []
    real = pitchcal.pipeline.calibrator.frame_evidence
    monkeypatch.setattr(pitchcal.pipeline.calibrator, "frame_evidence",
                        lambda im: made.append(threading.current_thread().name) or real(im))  # fmt: skip
    cal = Calibrator(tiny_kp)
    paths = sorted(frames[0].glob("f*.png"))[:2]
    plain = cal.calibrate_batch(paths)
    assert made == []
    halves = cal.solve_batch(cal.detect_batch(paths))
    assert len(made) == 2
    assert [r.camera.to_dict() if r.camera else None for r in plain] == [
        r.camera.to_dict() if r.camera else None for r in halves
    ]


def _steps_of(log: list[str], item: int):  # noqa: ANN202 - a generator of steps
    """An item's second half: even items wait for one piece of work done aside, odd ones for none."""
    log.append(f"start {item}")
    if item % 2 == 0:
        got = yield lambda: (threading.current_thread().name, item * 10)
        log.append(f"resume {item}")
        return (item, got)
    return (item, None)


def test_staged_map_gives_every_result_in_order_and_runs_the_waits_aside() -> None:
    from pitchcal.run import staged_map

    log: list[str] = []
    pulled: list[int] = []

    def items():
        for i in range(7):
            pulled.append(i)
            yield i

    first_threads: set[str] = set()

    def first(i: int) -> int:
        first_threads.add(threading.current_thread().name)
        return i

    out = staged_map(first, lambda i: _steps_of(log, i), items(), threads=2, ahead=2)
    assert next(out)[0] == 0
    assert len(pulled) <= 5  # lazily: the item whose steps ran, two ahead, and the next one started
    rest = list(out)
    results = [(0, ("pitchcal-aside_0", 0))] + rest
    assert [r[0] for r in results] == list(range(7))
    assert all(got == ("pitchcal-aside_0", i * 10) for i, got in results if i % 2 == 0)
    assert all(got is None for i, got in results if i % 2 == 1)
    assert first_threads <= {"pitchcal-stage_0", "pitchcal-stage_1"}
    # while item 0 waited for its work, item 1's second half ran: the wait did not hold the calling thread
    assert log.index("start 1") < log.index("resume 0")
    assert all(log.index(f"start {i}") < log.index(f"start {i + 1}") for i in range(6))


def test_staged_map_starts_the_first_halves_when_made_and_close_stops_it() -> None:
    from pitchcal.run import staged_map

    started = threading.Semaphore(0)
    pulled: list[int] = []

    def items():
        for i in range(10):
            pulled.append(i)
            yield i

    def first(i: int) -> int:
        started.release()
        return i

    out = staged_map(first, lambda i: _steps_of([], i), items(), threads=2, ahead=2)
    for _ in range(3):  # the first ahead + 1 first halves run before any result is asked for
        assert started.acquire(timeout=10)
    assert pulled == [0, 1, 2]
    assert next(out)[0] == 0
    out.close()
    assert len(pulled) <= 6
    with pytest.raises(StopIteration):
        next(out)
    with staged_map(first, lambda i: _steps_of([], i), range(4), threads=1, ahead=1) as run:
        assert [r[0] for r in run] == [0, 1, 2, 3]


def test_staged_map_throws_a_waits_exception_into_its_steps_and_raises_at_its_item() -> None:
    from pitchcal.run import staged_map

    def second(i: int):  # noqa: ANN202 - a generator of steps
        def work() -> int:
            raise ValueError(f"work of {i}")

        try:
            yield work
        except ValueError as e:
            if i == 3:
                raise RuntimeError("unhandled") from e
            return f"handled {e}"
        return "never"

    out = staged_map(lambda i: i, second, range(6), threads=2, ahead=1)
    assert [next(out) for _ in range(3)] == ["handled work of 0", "handled work of 1", "handled work of 2"]
    with pytest.raises(RuntimeError, match="unhandled"):
        next(out)

    def first(i: int) -> int:
        if i == 2:
            raise KeyError("first of 2")
        return i

    out = staged_map(first, lambda i: _steps_of([], i), range(5), threads=2, ahead=2)
    assert [next(out)[0] for _ in range(2)] == [0, 1]
    with pytest.raises(KeyError, match="first of 2"):
        next(out)


def test_run_steps_drives_steps_in_this_thread() -> None:
    from pitchcal.pipeline.steps import run_steps

    log: list[str] = []
    assert run_steps(_steps_of(log, 2)) == (2, (threading.current_thread().name, 20))
    assert run_steps(_steps_of(log, 1)) == (1, None)
    assert log == ["start 2", "resume 2", "start 1"]


def test_batches_in_flight_follow_the_model_passes_at_once() -> None:
    from pitchcal.run import pipeline_threads

    assert pipeline_threads(1, 4) == 2  # one batch in the model, one in calibration
    assert pipeline_threads(1, 4, passes=2) == 3
    assert pipeline_threads(1, 4, passes=0) == 2
    assert pipeline_threads(4, 4) == 3 and pipeline_threads(4, 4, passes=2) == 4  # + batches for the workers
    assert pipeline_threads(5, 2, passes=2) == 6


def test_folder_runs_of_several_batches_give_each_model_pass_half_the_cpus(monkeypatch) -> None:
    import pitchcal.run
    from pitchcal.cli.options import folder_threads

    monkeypatch.delenv("PITCHCAL_THREADS", raising=False)
    monkeypatch.setattr(pitchcal.run, "usable_cpus", lambda: 2)
    assert folder_threads(96, 4) == 1
    assert folder_threads(4, 4) is None and folder_threads(1, 4) is None  # one batch: the pass is the wait
    assert folder_threads(96, 4, workers=2) is None and folder_threads(96, 4, engine="ray") is None
    monkeypatch.setattr(pitchcal.run, "usable_cpus", lambda: 16)
    assert folder_threads(96, 4) == 8
    monkeypatch.setattr(pitchcal.run, "usable_cpus", lambda: 1)
    assert folder_threads(96, 4) is None
    monkeypatch.setattr(pitchcal.run, "usable_cpus", lambda: 2)
    monkeypatch.setenv("PITCHCAL_THREADS", "2")  # the user's setting wins
    assert folder_threads(96, 4) is None


def test_calibrate_many_streams_lazily_in_order_with_the_results_of_calibrate_batch(tiny_kp, frames, oracle):
    cal = Calibrator(tiny_kp)
    paths = sorted(frames[0].glob("*.*"))  # six frames and the unreadable broken.jpg
    plain = cal.calibrate_batch(paths)
    pulled: list[int] = []

    def stream():
        for i, p in enumerate(paths):
            pulled.append(i)
            yield p

    it = cal.calibrate_many(stream(), batch=2)
    first = next(it)
    assert first.id == paths[0].stem and len(pulled) <= 6  # at most a few batches read ahead
    got = [first, *it]
    assert [r.id for r in got] == [p.stem for p in paths]
    for a, b in zip(plain, got, strict=True):
        assert a.reason == b.reason and a.confidence == b.confidence
        assert (a.camera is None) == (b.camera is None)
        if a.camera is not None:
            assert a.camera.to_dict() == b.camera.to_dict()
    assert any(r.reason and r.reason.startswith("UNREADABLE") for r in got)
    named = list(cal.calibrate_many(paths[:3], batch=5, ids=["a", "b", "c"]))
    assert [r.id for r in named] == ["a", "b", "c"]
    with pytest.raises(ValueError, match="batch"):
        next(cal.calibrate_many(paths, batch=0))
    with pytest.raises(ValueError):
        list(cal.calibrate_many(paths[:3], ids=["a", "b"]))


def test_batched_pulls_lazily_and_keeps_the_short_tail() -> None:
    from pitchcal.run import batched

    pulled: list[int] = []

    def items():
        for i in range(7):
            pulled.append(i)
            yield i

    it = batched(items(), 3)
    assert next(it) == [0, 1, 2] and pulled == [0, 1, 2]
    assert list(it) == [[3, 4, 5], [6]]
    with pytest.raises(ValueError, match="batch size"):
        next(batched([1], 0))


def test_read_ahead_makes_the_items_in_another_thread_a_bounded_way_ahead() -> None:
    from pitchcal.run import read_ahead

    made: list[tuple[int, int]] = []
    closed = threading.Event()

    def items():
        try:
            for i in range(50):
                made.append((i, threading.get_ident()))
                yield i
        finally:
            closed.set()

    it = read_ahead(items(), 3)
    assert next(it) == 0
    deadline = time.monotonic() + 10.0  # the producer runs ahead on its own (however loaded the machine) ...
    while len(made) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)  # ... fills the queue, then waits
    assert 2 <= len(made) <= 5  # the item given, up to 3 queued and one held by the blocked producer
    assert {t for _, t in made} == {made[0][1]} and made[0][1] != threading.get_ident()
    it.close()  # the consumer stops early: the producer stops and its generator is closed
    assert closed.wait(2.0) and len(made) <= 6
    assert list(read_ahead(iter(range(20)), 2)) == list(range(20))
    with pytest.raises(ValueError, match="depth"):
        next(read_ahead([1], 0))


def test_read_ahead_raises_the_producers_error_where_its_item_would_be() -> None:
    from pitchcal.run import read_ahead

    def items():
        yield 1
        yield 2
        raise OSError("cut short")

    got = []
    with pytest.raises(OSError, match="cut short"):
        for x in read_ahead(items(), 4):
            got.append(x)
    assert got == [1, 2]


def test_the_model_timing_leaves_out_the_wait_for_another_batchs_model_pass(tiny_kp):
    cal = Calibrator(tiny_kp, flip_test=False, backend="torch")
    model = cal.detector.keypoint_net

    def slow(x):
        time.sleep(0.3)
        return model(x)

    cal.detector.keypoint_net = slow
    img = np.random.default_rng(0).integers(0, 255, (54, 96, 3), dtype=np.uint8)
    out: list = []
    workers = [threading.Thread(target=lambda: out.extend(cal.calibrate_batch([img]))) for _ in range(2)]
    for t in workers:
        t.start()
    for t in workers:
        t.join()
    model_s = sorted(r.timings["model"] for r in out)
    assert len(model_s) == 2 and 0.29 < model_s[0] and model_s[1] < model_s[0] + 0.25  # one waited 0.3 s for the other


def test_a_camera_that_cannot_be_written_is_reported_and_leaves_no_file(tmp_path, tiny_kp, frames, oracle, monkeypatch):
    from pitchcal.camera import Camera

    d, _ = frames
    to_json = Camera.to_json

    def failing(self, path, **kw):
        if Path(path).name == "camera_f1.json":
            Path(path).write_text("partial")  # a write that broke off
            raise OSError("No space left on device")
        return to_json(self, path, **kw)

    monkeypatch.setattr(Camera, "to_json", failing)
    out = tmp_path / "out"
    r = runner.invoke(app, ["calibrate", str(d), "--weights-keypoints", str(tiny_kp), "--out", str(out)])
    assert r.exit_code == 0, r.output
    recs = {x["id"]: x for x in map(json.loads, (out / "results.jsonl").read_text().splitlines())}
    assert recs["f1"]["found"] is False and recs["f1"]["reason"].startswith("WRITE_FAILED: OSError")
    assert not (out / "camera_f1.json").exists() and (out / "camera_f0.json").exists()
    assert json.loads((out / "summary.json").read_text())["reasons"]["WRITE_FAILED"] == 1


def test_solve_pool_equals_the_calibrators_own_solve(tiny_kp, frames, oracle):
    from pitchcal.run import SolvePool

    cal = Calibrator(tiny_kp)
    paths = sorted(frames[0].glob("f*.png"))[:3]
    plain = cal.calibrate_batch(paths)
    with SolvePool(cal, 2) as pool:
        pooled = cal.calibrate_batch(paths, solve_pool=pool)
    for a, b in zip(plain, pooled, strict=True):
        assert a.id == b.id and a.reason == b.reason and a.confidence == b.confidence
        assert a.camera is not None and b.camera is not None
        assert a.camera.to_dict() == b.camera.to_dict()


def test_model_batches_are_sliced_to_batch_size(tiny_kp):
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 255, (54, 96, 3), dtype=np.uint8) for _ in range(5)]
    whole = Calibrator(tiny_kp, flip_test=False, backend="torch")
    sliced = Calibrator(tiny_kp, flip_test=False, backend="torch", batch_size=2)
    calls = []
    model = sliced.detector.keypoint_net

    def counting(x):
        calls.append(len(x))
        return model(x)

    sliced.detector.keypoint_net = counting
    a, _ = whole.detector.detect(imgs)
    b, _ = sliced.detector.detect(imgs)
    assert calls == [2, 2, 1]
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-4)
    with pytest.raises(ValueError, match="batch_size"):
        Calibrator(tiny_kp, batch_size=0)


def test_precision_is_fp16_on_cuda_only(tiny_kp, caplog):
    assert Calibrator(tiny_kp).precision == "fp32"
    assert Calibrator(tiny_kp, precision="fp16").precision == "fp32"  # no CUDA here: fp32 with a warning
    assert "fp16 runs on CUDA only" in caplog.text or torch.cuda.is_available()
    with pytest.raises(ValueError, match="precision"):
        Calibrator(tiny_kp, precision="int4")
    with pytest.raises(WeightsError, match="int8"):  # int8 is the shipped default model's (or an int8 .onnx)
        Calibrator(tiny_kp, precision="int8")
    # the fp16 path itself (autocast around the model passes, heatmaps decoded in fp32) runs where CUDA is absent:
    # torch then disables the CUDA autocast, so the points equal fp32's
    cal = Calibrator(tiny_kp, backend="torch", batch_size=2)
    imgs = [np.random.default_rng(i).integers(0, 255, (54, 96, 3), dtype=np.uint8) for i in range(3)]
    ref, _ = cal.detector.detect(imgs)
    cal.detector.keypoint_net.precision = "fp16"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "CUDA is not available": autocast disabled
        got, _ = cal.detector.detect(imgs)
    np.testing.assert_array_equal(ref, got)


def test_engine_errors_are_one_line(tmp_path, tiny_kp, frames, monkeypatch):
    import pitchcal.run as run

    d, _ = frames
    base = ["calibrate", str(d), "--out", str(tmp_path / "o"), "--weights-keypoints", str(tiny_kp)]
    r = runner.invoke(app, [*base, "--engine", "spark"])
    assert r.exit_code == 2 and "expected one of local, ray" in r.output
    r = runner.invoke(app, [*base, "--address", "10.0.0.1:6379"])
    assert r.exit_code == 2 and "needs --engine ray" in r.output

    def no_ray():
        raise EngineError("--engine ray needs Ray, which is not installed: pip install 'pitchcal[ray]'")

    monkeypatch.setattr(run, "require_ray", no_ray)
    r = runner.invoke(app, [*base, "--engine", "ray"])
    assert r.exit_code == 2 and "pip install 'pitchcal[ray]'" in r.output
    assert not (tmp_path / "o").exists()


def test_video_workers_write_the_files_of_one_worker(tmp_path):
    from _video_helpers import OracleDetector, gt_sequence, per_frame_results, write_video
    from pitchcal.video import process_video

    cams, _ = gt_sequence(12)
    video = write_video(tmp_path / "v.mp4", cams)
    res = per_frame_results(cams)

    class Slow(OracleDetector):  # batches finish out of order when they overlap
        def __call__(self, frames):
            time.sleep(0.02 * (len(self.seen) % 3 == 0))
            return super().__call__(frames)

    s1 = process_video(video, tmp_path / "a", OracleDetector(res), batch=5)
    s2 = process_video(video, tmp_path / "b", Slow(res), batch=5, workers=3)
    assert s1.frames_processed == s2.frames_processed == len(cams)
    assert s1.with_camera_per_frame > 0
    for name in ("cameras.jsonl", "raw.jsonl"):
        a = (tmp_path / "a" / name).read_text()
        b = (tmp_path / "b" / name).read_text()
        assert a == b, name


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_ray_engine_writes_the_files_of_a_local_run(tmp_path, frames, local_ray):
    """A local Ray of 2 workers: the same results.jsonl and cameras as the local run; videos one task each."""
    from _video_helpers import write_video

    d, _ = frames
    base = ["calibrate", str(d), "--batch", "2", "--size", "960x540", "--no-flip-test"]  # the default model
    r1 = runner.invoke(app, [*base, "--out", str(tmp_path / "local")])
    assert r1.exit_code == 0, r1.output
    r2 = runner.invoke(app, [*base, "--out", str(tmp_path / "ray"), "--engine", "ray", "--workers", "2"])
    assert r2.exit_code == 0, r2.output
    local, remote = _outputs(tmp_path / "local"), _outputs(tmp_path / "ray")
    assert sum(r["found"] for r in local[0]) >= 3
    assert [r["id"] for r in local[0]] == [r["id"] for r in remote[0]]
    assert local == remote
    s = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert s["reasons"] == {"UNREADABLE_IMAGE": 1}
    r3 = runner.invoke(app, [*base, "--out", str(tmp_path / "ray"), "--engine", "ray", "--workers", "2"])
    assert r3.exit_code == 0 and json.loads((tmp_path / "ray" / "summary.json").read_text())["processed_now"] == 1
    # videos: one task each; a file that is no video is reported and the others are done
    vids = [write_video(tmp_path / f"v{i}.mp4", [None] * 6) for i in range(2)]
    (tmp_path / "junk.mp4").write_bytes(b"not a video")
    r4 = runner.invoke(app, ["video", *map(str, vids), str(tmp_path / "junk.mp4"), "--out", str(tmp_path / "vids"),
                             "--engine", "ray", "--workers", "2", "--batch", "4"])  # fmt: skip
    assert r4.exit_code == 1, r4.output
    assert "junk.mp4" in r4.output
    for v in ("v0", "v1"):
        lines = (tmp_path / "vids" / v / "cameras.jsonl").read_text().splitlines()
        assert len(lines) == 6
    assert json.loads((tmp_path / "vids" / "junk" / "summary.json").read_text())["error"]


def test_a_ray_video_task_runs_one_batch_at_a_time(tmp_path, monkeypatch) -> None:
    """A Ray actor holds one CPU: its video goes through one batch at a time, where the local run keeps two (or
    more with --workers) in flight."""
    import pitchcal.video as video_pkg
    from pitchcal.players import jobs
    from pitchcal.video import VideoConfig

    seen: list[int] = []

    class Summary:
        def to_dict(self) -> dict:
            return {}

    def fake_process_video(*args, workers: int, **kwargs):
        seen.append(workers)
        return Summary()

    monkeypatch.setattr(video_pkg, "process_video", fake_process_video)
    opts = {"every": 1, "batch": 4, "overlay": False, "config": VideoConfig()}
    task = (str(tmp_path / "a.mp4"), str(tmp_path / "out"), opts)
    assert jobs.video_task((None, "key"), task) == (task[0], {"interpolated": 0}, None)
    jobs.run_video(tmp_path / "a.mp4", tmp_path / "out", None, "key", opts, None)  # the local run
    jobs.run_video(tmp_path / "a.mp4", tmp_path / "out", None, "key", opts, None, workers=3)
    assert seen == [1, 2, 3]
