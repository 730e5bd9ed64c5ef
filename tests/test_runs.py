"""pipeline/runs.py: one run key (the digest of a settings document) and the one ownership check, for the resume
files of ``calibrate`` (results.jsonl), ``video`` (raw.jsonl) and ``synth`` (.synth-run). Each file as the code
before the one digest wrote it still resumes: the tests write that format by hand."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pitchcal
from pitchcal.calibrate import SolverConfig
from pitchcal.pipeline.runs import RESULT_SETTINGS, RunKey, digest, done_records, read_records, run_key


def _calibrator(tmp_path: Path, **settings: Any) -> SimpleNamespace:
    weights = tmp_path / "kp.safetensors"
    weights.write_bytes(b"weights of the keypoint model")
    base = {"weights_keypoints": str(weights), "weights_lines": None, "solver": SolverConfig(), "input_wh": (480, 270),
            "min_keypoint_confidence": 0.2, "flip_test": True, "refine_image": True, "backend": "onnx"}  # fmt: skip
    return SimpleNamespace(**{**base, **settings})


def _key_as_written_until_2026_12_24(calibrator: Any, size: tuple[int, int] | None) -> str:
    """The results.jsonl / raw.jsonl key of the code before the one digest, written out again here."""
    h = hashlib.sha256(pitchcal.__version__.encode())
    for attr in ("weights_keypoints", "weights_lines"):
        w = getattr(calibrator, attr, None)
        h.update(attr.encode())
        if w and Path(w).is_file():
            h.update(hashlib.sha256(Path(w).read_bytes()).digest())
    for attr in RESULT_SETTINGS:
        h.update(f"{attr}={getattr(calibrator, attr, None)!r}".encode())
    h.update(f"size={size!r}".encode())
    return h.hexdigest()[:16]


def test_digest_is_canonical_json_and_the_synth_key() -> None:
    doc = {"seed": 5, "config": {"image_wh": (160, 90), "blur": 0.5}, "version": "0.1.0"}
    text = json.dumps(doc, sort_keys=True, default=list)  # the .synth-run key's formula
    assert digest(doc) == hashlib.sha256(text.encode()).hexdigest()[:16]
    assert digest({"version": "0.1.0", "config": {"blur": 0.5, "image_wh": [160, 90]}, "seed": 5}) == digest(doc)
    assert digest({**doc, "seed": 6}) != digest(doc)


def test_run_key_follows_weights_bytes_settings_and_size_and_accepts_the_earlier_key(tmp_path: Path) -> None:
    cal = _calibrator(tmp_path)
    key = run_key(cal, (960, 540))
    assert key.owns(key.value) and key.owns(_key_as_written_until_2026_12_24(cal, (960, 540)))
    assert not key.owns(None) and not key.owns(["x"]) and not key.owns("0" * 16)
    assert run_key(_calibrator(tmp_path, batch_size=16), (960, 540)) == key  # the batch size changes no result
    for other in (run_key(cal, None), run_key(_calibrator(tmp_path, flip_test=False), (960, 540))):
        assert other.value != key.value and not other.owns(key.value)
    Path(cal.weights_keypoints).write_bytes(b"other weights")
    assert run_key(cal, (960, 540)).value != key.value


def test_flip_below_is_in_the_key_only_where_it_selects_images(tmp_path: Path) -> None:
    """The adaptive flip test's results have keys of their own (one per threshold); the flip test on every image
    (or on none) keeps the key pitchcal wrote before the threshold existed, so those runs still resume."""
    every = run_key(_calibrator(tmp_path, flip_below=1.0, flip_adaptive=False), None)
    assert every.owns(_key_as_written_until_2026_12_24(_calibrator(tmp_path), None))
    adaptive = {t: run_key(_calibrator(tmp_path, flip_below=t, flip_adaptive=True), None) for t in (0.5, 0.9)}
    assert len({every.value, *(k.value for k in adaptive.values())}) == 3
    assert not adaptive[0.9].owns(every.value) and not every.owns(adaptive[0.9].value)


def test_results_jsonl_of_the_earlier_key_resumes_and_is_taken_over(tmp_path: Path) -> None:
    """A results.jsonl whose records carry the key the earlier code wrote: a rerun calibrates nothing, and the
    file's last records then name the key summary.json does."""
    from pitchcal.pipeline.folder import calibrate_folder

    cal = _calibrator(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    old = _key_as_written_until_2026_12_24(cal, (960, 540))
    (out / "camera_a.json").write_text("{}")
    recs = [{"id": "a", "run_key": old, "input": "a.png", "found": True, "reason": None, "confidence": 0.9,
             "image_wh": [960, 540], "timings": {}},
            {"id": "b", "run_key": old, "input": "b.png", "found": False, "reason": "TOO_FEW_POINTS",
             "confidence": 0.0, "image_wh": [960, 540], "timings": {}}]  # fmt: skip
    (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    inputs = {"a": tmp_path / "a.png", "b": tmp_path / "b.png"}
    summary = calibrate_folder(inputs, out, cal, size=(960, 540), quiet=True)  # no model: nothing is left to do
    assert (summary["processed_now"], summary["resumed"], summary["found"]) == (0, 2, 1)
    new = run_key(cal, (960, 540)).value
    assert summary["run_key"] == new != old
    assert set(done_records(read_records(out), out, new)) == {"a", "b"}  # as `calibrate --list` reads them
    again = calibrate_folder(inputs, out, cal, size=(960, 540), quiet=True)
    assert again["processed_now"] == 0 and len(read_records(out)) == 4  # taken over once


def test_done_records_takes_a_key_string_as_a_key_of_its_own(tmp_path: Path) -> None:
    (tmp_path / "results.jsonl").write_text(
        json.dumps({"id": "a", "found": False, "reason": "TOO_FEW_POINTS", "run_key": "k"}) + "\n"
        + json.dumps({"id": "b", "found": False, "reason": "TOO_FEW_POINTS", "signature": "old"}) + "\n"
    )  # fmt: skip
    records = read_records(tmp_path)
    assert list(done_records(records, tmp_path, "k")) == ["a"]
    assert list(done_records(records, tmp_path, RunKey("k", ("old",)))) == ["a", "b"]
    assert list(done_records(records, tmp_path)) == ["a", "b"]


def test_holding_accepts_a_document_with_an_earlier_inner_key() -> None:
    inner = RunKey("new", ("old",))
    meta = {"input": "/v.mp4", "size": 10, "every": 1, "detector": "new"}
    key = inner.holding(meta, "detector")
    assert key.owns(digest(meta)) and key.owns(digest({**meta, "detector": "old"}))
    assert not key.owns(digest({**meta, "detector": "other"})) and not key.owns(digest({**meta, "every": 2}))


def test_synth_run_file_as_written_today_resumes(tmp_path: Path) -> None:
    from pitchcal.synth.frames import SynthConfig
    from pitchcal.synth.writer import RUN_FILE, write_split

    cfg = SynthConfig(image_wh=(160, 90))
    out = tmp_path / "split"
    write_split(out, 2, seed=3, config=cfg)
    doc = {"seed": 3, "config": dataclasses.asdict(cfg), "version": pitchcal.__version__}
    key = hashlib.sha256(json.dumps(doc, sort_keys=True, default=list).encode()).hexdigest()[:16]
    (out / RUN_FILE).write_text(json.dumps({"run_key": key, **doc}, indent=1, default=list) + "\n")
    assert [r.skipped for r in write_split(out, 2, seed=3, config=cfg)] == [True, True]
    assert json.loads((out / RUN_FILE).read_text())["run_key"] == key
