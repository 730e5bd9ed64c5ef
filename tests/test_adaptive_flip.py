"""The adaptive flip test (``Calibrator(flip_below=...)``): the mirrored pass runs only for the images whose camera
from the image alone is in doubt, and for those it gives the flip test's own result."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pitchcal.pipeline import Calibrator, load_image

FRAMES = sorted((Path(__file__).resolve().parent / "data" / "real_kp32" / "valid" / "images").glob("*.jpg"))


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    from pitchcal.synth import render_frame

    real = [load_image(p) for p in FRAMES[:3]]
    return real + [render_frame(990001, i).image for i in range(3)] + [np.full((540, 960, 3), 90, np.uint8)]


@pytest.fixture(scope="module")
def every() -> Calibrator:
    return Calibrator(flip_below=1.0)


def test_the_mirrored_pass_completes_the_flip_test(every: Calibrator, images: list[np.ndarray]) -> None:
    """The direct pass and, later, the mirrors of some images give what one pass of the images with their mirrors
    gives (the same maps: ONNX Runtime's batch size moves them by rounding only)."""
    det = every.detector
    imgs = images[:4]
    both, _ = det.detect(imgs)
    kps, _, direct = det.detect_direct(imgs)
    assert len(direct.heat) == 4
    some, _ = det.detect_mirrored(imgs, direct, [1, 3])
    assert some.shape == (2, 57, 3)
    found = np.isfinite(both[[1, 3]])
    assert (np.isfinite(some) == found).all()
    np.testing.assert_allclose(some[found], both[[1, 3]][found], atol=2e-3)
    assert np.nanmax(np.abs(kps[:, :, :2] - both[:, :, :2])) > 0.01  # the mirror does change the points


def _homographies(results: list) -> list:  # type: ignore[type-arg]
    return [None if r.camera is None else r.camera.homography() / r.camera.homography()[2, 2] for r in results]


def test_only_the_images_in_doubt_are_mirrored_and_they_get_the_flip_tests_result(
    every: Calibrator, images: list[np.ndarray]
) -> None:
    alone = Calibrator(flip_test=False).calibrate_batch(images)
    conf = np.array([r.confidence for r in alone])
    assert alone[-1].camera is None  # the grey frame
    cut = float(np.median(conf[:-1]))  # a threshold with images on both sides of it
    adaptive = Calibrator(flip_below=cut)
    assert adaptive.flip_adaptive
    got = adaptive.calibrate_batch(images)
    flipped = every.calibrate_batch(images)
    doubt = [r.reason != "TOO_FEW_POINTS" and (bool(c < cut) or r.camera is None) for c, r in zip(conf, alone, strict=True)]
    assert [r.mirrored for r in got] == doubt
    # the grey frame: too few keypoints for any camera, not mirrored
    assert 0 < sum(r.mirrored for r in got) < len(images) and not got[-1].mirrored and got[-1].reason == "TOO_FEW_POINTS"
    for g, a, f, h_g, h_a, h_f in zip(got, alone, flipped, _homographies(got), _homographies(alone),
                                      _homographies(flipped), strict=True):  # fmt: skip
        ref, h_ref = (f, h_f) if g.mirrored else (a, h_a)
        assert (g.camera is None) == (ref.camera is None) and g.confidence == pytest.approx(ref.confidence, abs=2e-3)
        if h_g is not None:
            np.testing.assert_allclose(h_g, h_ref, rtol=1e-3, atol=1e-3)
    assert all(r.mirrored for r in flipped) and not any(r.mirrored for r in alone)


def test_a_pipelined_stream_gives_each_batch_its_calibrate_batch_result_with_the_mirrored_passes_aside(
    images: list[np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``calibrate_many`` (as ``pitchcal calibrate``): the model halves of the next batches in the pipeline's
    threads, every solve in the calling thread, the flip test's mirrored passes in a thread of their own while
    the next batch is calibrated; the results are :meth:`calibrate_batch`'s of each batch, to the last bit."""
    import threading

    from pitchcal.pipeline.detector import Detector
    from pitchcal.pipeline.solver import FrameSolver

    cal = Calibrator(flip_below=0.97)  # doubts some of these images and not others
    one_by_one = [r for k in range(0, len(images), 2)
                  for r in cal.calibrate_batch(images[k : k + 2], ids=[str(k), str(k + 1)][: len(images[k : k + 2])])]  # fmt: skip
    assert 0 < sum(r.mirrored for r in one_by_one) < len(images)
    seen: dict[str, set[str]] = {"solve": set(), "mirrored": set()}

    def recording(kind: str, fn):  # noqa: ANN202 - a wrapper of either method
        def wrapped(self, *args):  # noqa: ANN202
            seen[kind].add(threading.current_thread().name)
            return fn(self, *args)

        return wrapped

    monkeypatch.setattr(FrameSolver, "solve", recording("solve", FrameSolver.solve))
    monkeypatch.setattr(Detector, "detect_mirrored", recording("mirrored", Detector.detect_mirrored))
    piped = list(cal.calibrate_many(images, batch=2))
    assert seen["solve"] == {threading.current_thread().name}
    assert seen["mirrored"] and all(n.startswith("pitchcal-aside") for n in seen["mirrored"])
    assert [r.id for r in piped] == [r.id for r in one_by_one]
    for a, b in zip(one_by_one, piped, strict=True):
        assert (a.reason, a.confidence, a.mirrored) == (b.reason, b.confidence, b.mirrored)
        assert (a.camera is None) == (b.camera is None)
        if a.camera is not None:
            assert a.camera.to_dict() == b.camera.to_dict()


def test_mirror_first_gives_the_doubted_images_their_flip_test_result_without_the_direct_solve(
    images: list[np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``mirror_first`` (the keyframe follower's, on views it expects doubt on): the images with enough keypoints
    are solved once, on the flip test's keypoints, with the same result the adaptive flip test gives them when it
    doubts them; an image with too few keypoints (the grey frame) is solved on its direct pass as before."""
    from pitchcal.pipeline.solver import FrameSolver

    cal = Calibrator(flip_below=0.999)  # nearly sure to doubt every image with enough keypoints
    plain = cal.calibrate_batch(images)
    assert cal.flip_adaptive and [r.mirrored for r in plain] == [True] * (len(images) - 1) + [False]
    solves: list[str] = []
    orig = FrameSolver.solve

    def counted(self, name, *a, **k):  # type: ignore[no-untyped-def]
        solves.append(name)
        return orig(self, name, *a, **k)

    monkeypatch.setattr(FrameSolver, "solve", counted)
    ids = [str(i) for i in range(len(images))]
    got = cal.calibrate_batch(images, ids=ids, mirror_first=True)
    assert sorted(solves) == sorted(ids)  # one solve an image: none of a direct pass thrown away
    assert [r.mirrored for r in got] == [r.mirrored for r in plain] and got[-1].reason == "TOO_FEW_POINTS"
    for g, p in zip(got, plain, strict=True):
        assert g.reason == p.reason and g.confidence == p.confidence
        assert (g.camera is None) == (p.camera is None)
        if g.camera is not None:
            assert g.camera.to_dict() == p.camera.to_dict()
    solves.clear()
    cal.calibrate_batch(images, ids=ids)
    assert len(solves) == len(images) + sum(r.mirrored for r in plain)  # without it: the direct solve first


def test_flip_below_bounds_and_no_image_refinement(images: list[np.ndarray]) -> None:
    """0: only the images without a camera are mirrored (not those with too few keypoints for one); without the
    image refinement there is no image confidence to select with, so every image is."""
    none = Calibrator(flip_below=0.0).calibrate_batch(images)
    assert [r.mirrored for r in none] == [r.camera is None and r.reason != "TOO_FEW_POINTS" for r in none]
    plain = Calibrator(refine_image=False)
    assert not plain.flip_adaptive and all(r.mirrored for r in plain.calibrate_batch(images[:2]))


def test_a_failed_solve_is_mirrored_but_too_few_keypoints_are_not(
    images: list[np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The mirror rescued some cameras the solver rejected (RMSE, focal, below the pitch: 3 of 200 synthetic
    frames) but hardly any image whose direct pass found too few keypoints (``bench/results/flip_below.md``)."""
    from pitchcal.pipeline import ImageResult
    from pitchcal.pipeline.solver import FrameSolver

    cal = Calibrator()
    fails = {"a": "RMSE_TOO_HIGH", "b": "TOO_FEW_POINTS"}
    monkeypatch.setattr(FrameSolver, "solve", lambda self, name, *_: ImageResult(name, None, reason=fails[name]))
    got = cal.calibrate_batch(images[:2], ids=["a", "b"])
    assert [(r.id, r.mirrored) for r in got] == [("a", True), ("b", False)]


def test_calibrate_records_which_images_were_mirrored(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pitchcal.cli import app

    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["calibrate", *map(str, FRAMES[:2]), "--out", str(out), "--flip-below", "1"])
    assert r.exit_code == 0, r.output
    recs = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [rec["mirrored"] for rec in recs] == [True, True]
    r = CliRunner().invoke(app, ["calibrate", *map(str, FRAMES[:2]), "--out", str(out), "--flip-below", "2"])
    assert r.exit_code == 2 and "--flip-below" in r.output


def test_evidence_given_to_calibrate_batch_is_not_made_again(
    images: list[np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The video pipeline gives each frame's marking evidence: the same results, with none made in the solver (also
    not for the second solve of an image the adaptive flip test doubts)."""
    import pitchcal.evidence.judge as judge
    from pitchcal.evidence import marking_evidence, to_calibration_frame

    cal = Calibrator(flip_below=0.95)
    plain = cal.calibrate_batch(images)
    assert any(r.mirrored for r in plain)
    given = [marking_evidence(to_calibration_frame(im)) for im in images]

    def refused(*a: object, **k: object) -> None:
        raise AssertionError("marking evidence made again")

    monkeypatch.setattr(judge, "marking_evidence", refused)
    got = cal.calibrate_batch(images, evidence=given)
    for g, p in zip(got, plain, strict=True):
        assert g.reason == p.reason and g.confidence == p.confidence and g.mirrored == p.mirrored
        assert (g.camera is None) == (p.camera is None)
        if g.camera is not None:
            assert g.camera.to_dict() == p.camera.to_dict()
    with pytest.raises(ValueError, match="evidence"):
        cal.calibrate_batch(images, evidence=given[:2])


@pytest.mark.parametrize("threads", [1, 2])
def test_model_passes_take_turns_only_when_their_threads_would_share_cpus(
    threads: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two threads' model passes run side by side when each pass's threads leave the other a CPU (``threads=1`` on
    two CPUs), one after the other when a pass takes the CPUs."""
    import threading

    import pitchcal.run
    from pitchcal.pipeline import Detector

    monkeypatch.setattr(pitchcal.run, "usable_cpus", lambda: 2)
    det = Detector(threads=threads)
    both_in = threading.Barrier(2, timeout=2.0)
    met: list[bool] = []

    def run() -> object:
        try:
            both_in.wait()
            met.append(True)
        except threading.BrokenBarrierError:
            met.append(False)
        return None

    workers = [threading.Thread(target=det._locked, args=(run,)) for _ in range(2)]  # type: ignore[arg-type]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert met == ([True, True] if threads == 1 else [False, False])
