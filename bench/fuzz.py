"""Property-based fuzzing of every reader and command input: ``python bench/fuzz.py --cases N``.

Hypothesis generates hostile variants of real inputs (SoccerNet annotation JSON, camera JSON, cameras.jsonl,
results.jsonl and raw.jsonl resume files, keypoint JSONL, YOLO/Roboflow label files with data.yaml, training and
solver configs, images, videos, the CSVs of ``project`` / ``minimap``): structural edits of the JSON/YAML (a value
replaced by a hostile one, a key deleted), byte edits (cut at a random offset, bytes flipped or inserted), random
bytes, empty files, images whose header claims huge dimensions. Each case runs in-process in a worker process under
a per-case time limit (a command through the ``pitchcal`` console script of the installed distribution, the
program users run) and ends as one of

- ``ok``: a result;
- ``rejected``: the reader's documented error (or the command's exit code with its ``error:`` line);
- ``crash``: any other exception, or a traceback in a command's output (a bug);
- ``hang``: over the time limit (the worker is killed and replaced).

The property is "no crash, no hang" and every generated case is counted. Writes ``bench/results/fuzz.md``
(``--report``); ``tests/test_fuzz.py`` runs a fixed-seed sample of this harness.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import multiprocessing as mp
import os
import struct
import sys
import tempfile
import time
import traceback
import zlib
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
OUTCOMES = ("ok", "rejected", "crash", "hang")

Case = dict[str, Any]
"""``files``: name -> bytes written into the case's folder; other keys are the target's arguments."""


# ------------------------------------------------------------------------------------------------ strategies
def _flip(base: bytes, edits: list[tuple[int, int]]) -> bytes:
    b = bytearray(base)
    for pos, val in edits:
        if b:
            b[pos % len(b)] = val
    return bytes(b)


def mutated(base: bytes) -> st.SearchStrategy[bytes]:
    """``base`` as is, cut at a random offset, with bytes flipped or inserted, or replaced by random bytes."""
    n = len(base)
    return st.one_of(
        st.just(base),
        st.integers(0, max(n - 1, 0)).map(lambda k: base[:k]),
        st.lists(st.tuples(st.integers(0, max(n - 1, 0)), st.integers(0, 255)), min_size=1, max_size=8).map(
            lambda e: _flip(base, e)
        ),
        st.tuples(st.integers(0, n), st.binary(min_size=1, max_size=64)).map(lambda t: base[: t[0]] + t[1] + base[t[0] :]),
        st.binary(max_size=512),
    )


HOSTILE_SCALARS: st.SearchStrategy[Any] = st.sampled_from(
    [None, True, False, 0, -1, 1, 2**31, 10**30, -(10**30), 0.5, -0.0, 1e308, -1e308, float("nan"), float("inf"),
     float("-inf"), "", "x", "nan", "1e999", "\u0000", "é" * 3, [], {}, [[]], [None], [0, 0], [1e308, -1e308]]
)  # fmt: skip
HOSTILE = st.one_of(
    HOSTILE_SCALARS,
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
        lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
        max_leaves=8,
    ),
)
_DELETE = object()


def _paths(obj: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a value inside ``obj`` (dict keys and list indices), ``obj`` itself first."""
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:64]):  # long lists: their first values are enough
            out += _paths(v, (*prefix, i))
    return out


def _edit(obj: Any, edits: list[tuple[int, Any]]) -> Any:
    obj = copy.deepcopy(obj)
    for where, shared in edits:
        value = shared if shared is _DELETE else copy.deepcopy(shared)  # never edit a strategy's own value
        paths = _paths(obj)
        path = paths[where % len(paths)]
        if not path:
            obj = None if value is _DELETE else value
            continue
        parent = obj
        for k in path[:-1]:
            parent = parent[k]
        if value is _DELETE:
            del parent[path[-1]]
        else:
            parent[path[-1]] = value
    return obj


def json_variant(base: Any) -> st.SearchStrategy[Any]:
    """``base`` with up to four values replaced by hostile ones or deleted."""
    edit = st.tuples(st.integers(0, 10**6), st.one_of(HOSTILE, st.just(_DELETE)))
    return st.lists(edit, max_size=4).map(lambda e: _edit(base, e))


def json_bytes(base: Any) -> st.SearchStrategy[bytes]:
    """A JSON file: a structural variant of ``base``, sometimes byte-edited as well."""
    text = json_variant(base).map(lambda o: json.dumps(o).encode())
    return st.one_of(text, text, text.flatmap(mutated))


def jsonl_bytes(base_lines: list[Any]) -> st.SearchStrategy[bytes]:
    """A JSONL file: lines that are variants of the base lines, blank or garbage, sometimes cut anywhere."""
    line = st.one_of(
        st.sampled_from(base_lines).flatmap(lambda b: json_variant(b).map(json.dumps)),
        st.sampled_from(base_lines).map(json.dumps),
        st.just(""),
        st.binary(max_size=40).map(lambda b: b.decode("latin-1")),
    )
    doc = st.lists(line, max_size=8).map(lambda ls: ("\n".join(ls) + "\n").encode())
    return st.one_of(doc, doc.flatmap(mutated))


def yaml_bytes(base: dict[str, Any]) -> st.SearchStrategy[bytes]:
    import yaml

    def dump(o: Any) -> bytes:
        try:
            return yaml.safe_dump(o, sort_keys=False).encode()
        except yaml.YAMLError:
            return json.dumps(o).encode()  # JSON is YAML

    text = json_variant(base).map(dump)
    return st.one_of(text, text, text.flatmap(mutated))


CSV_TOKENS = st.sampled_from(
    ["", "0", "1", "-1", "480", "270", "nan", "inf", "-inf", "1e400", "abc", "3.5", "1,2", '"', "\u00e9", "  7 ",
     "999999999999999999999", "0x10", "-0"]
)  # fmt: skip
CSV_COLUMNS = st.sampled_from(["x", "y", "frame", "team", "id", "pitch_x", "pitch_y", "z", "", "x ", "X"])


def csv_bytes() -> st.SearchStrategy[bytes]:
    header = st.lists(CSV_COLUMNS, max_size=6)
    rows = st.lists(st.lists(CSV_TOKENS, max_size=7), max_size=6)
    doc = st.tuples(header, rows).map(
        lambda hr: ("\n".join([",".join(hr[0]), *(",".join(r) for r in hr[1])]) + "\n").encode()
    )
    return st.one_of(doc, doc, doc.flatmap(mutated), st.sampled_from([b"", b"\xef\xbb\xbfx,y\n1,2\n", b"\n\n"]))


# ------------------------------------------------------------------------------------------------ base inputs
@dataclasses.dataclass
class Bases:
    """Real inputs the strategies vary: read from the repository's test data or made once."""

    annotation: Any
    camera: dict[str, Any]
    camera_bytes: bytes
    keypoint_record: dict[str, Any]
    yolo_label: bytes
    yolo_image: bytes
    configs: dict[str, dict[str, Any]]
    images: list[bytes]
    videos: list[bytes]
    raw_lines: list[Any]
    cameras_lines: list[Any]
    results_lines: list[Any]


def _png_header_only(w: int, h: int) -> bytes:
    """A PNG whose header claims w x h pixels, followed by one tiny IDAT: a huge image in a tiny file."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 16)) + chunk(b"IEND", b"")


def _jpeg_with_size(jpg: bytes, w: int, h: int) -> bytes:
    """``jpg`` with its SOF0 frame header claiming w x h."""
    i = jpg.find(b"\xff\xc0")
    if i < 0:
        return jpg
    return jpg[: i + 5] + struct.pack(">HH", h, w) + jpg[i + 9 :]


def make_bases(work: Path) -> Bases:
    import cv2
    import numpy as np

    from pitchcal.calibrate import SolverConfig
    from pitchcal.camera import Camera
    from pitchcal.synth.annotator import true_keypoints

    cam_path = DATA / "cameras" / "nbjw_01610.json"
    cam = Camera.from_json(cam_path)
    kp = true_keypoints(cam, (960, 540))
    kp_rec = {"id": "f0", "keypoints": [None if not np.isfinite(p[0]) else [float(p[0]), float(p[1])] for p in kp]}
    labels = sorted((DATA / "real_kp32" / "valid" / "labels").glob("*.txt"))[0]
    image = (DATA / "real_kp32" / "valid" / "images" / (labels.stem + ".jpg")).read_bytes()
    import yaml

    configs = {p.stem: yaml.safe_load(p.read_text()) for p in sorted((ROOT / "configs").glob("*.yaml"))}
    configs["solver"] = json.loads(json.dumps(dataclasses.asdict(SolverConfig()), default=str))
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (36, 64, 3), dtype=np.uint8)
    images = [cv2.imencode(".png", img)[1].tobytes(), cv2.imencode(".jpg", img)[1].tobytes(),
              cv2.imencode(".png", (img[:, :, 0].astype(np.uint16) * 257))[1].tobytes(),  # 16-bit grey
              cv2.imencode(".png", np.dstack([img, img[:, :, :1]]).astype(np.uint16) * 257)[1].tobytes(),  # 16-bit BGRA
              cv2.imencode(".png", np.dstack([img, img[:, :, :1]]))[1].tobytes(),  # alpha
              cv2.imencode(".png", img[:1, :1])[1].tobytes(), cv2.imencode(".png", img[:1, :7])[1].tobytes(),
              cv2.imencode(".bmp", img[:5, :3])[1].tobytes(), cv2.imencode(".webp", img)[1].tobytes(),
              _png_header_only(100_000, 100_000), _png_header_only(2**31 - 1, 1), _png_header_only(0, 5),
              _jpeg_with_size(cv2.imencode(".jpg", img)[1].tobytes(), 65500, 65500)]  # fmt: skip
    videos, raw, cams = _video_bases(work, cam)
    results = [{"id": "f0", "run_key": "k", "input": "f0.png", "found": True, "reason": None, "confidence": 0.9,
                "image_wh": [960, 540], "timings": {"model": 0.1}},
               {"id": "f1", "run_key": "k", "input": "f1.png", "found": False, "reason": "UNEXPECTED: x",
                "confidence": 0.0, "image_wh": None, "timings": {}}]  # fmt: skip
    return Bases(json.loads((DATA / "annotations" / "00028.json").read_text()), json.loads(cam_path.read_text()),
                 cam_path.read_bytes(), kp_rec, labels.read_bytes(), image, configs, images, videos, raw, cams,
                 results)  # fmt: skip


def fake_detector(camera: Any) -> Callable[[list[Any]], list[Any]]:
    """A detector that finds ``camera`` (rescaled to the frame) in every frame: the video pipeline without a model."""
    from pitchcal.video import FrameCalibration

    def detect(images: list[Any]) -> list[Any]:
        return [FrameCalibration(0, camera.rescaled((im.shape[1], im.shape[0])), 0.9) for im in images]

    return detect


def _video_bases(work: Path, cam: Any) -> tuple[list[bytes], list[Any], list[Any]]:
    """A 12-frame 64x36 mp4 of pitchcal's writer, an MJPG AVI of OpenCV's, the mp4 with no video stream (its track
    declared sound), and the raw.jsonl / cameras.jsonl lines of a run over the first."""
    import cv2
    import numpy as np

    from pitchcal._io import read_jsonl
    from pitchcal.video import VideoWriter, process_video

    frames = [np.full((36, 64, 3), (40, 120 + 5 * i, 40), np.uint8) for i in range(12)]
    ours = work / "ours.mp4"
    w = VideoWriter(ours, 25.0, (64, 36))
    for f in frames:
        w.write(f)
    w.close()
    theirs = work / "cv.avi"
    vw = cv2.VideoWriter(str(theirs), cv2.VideoWriter.fourcc(*"MJPG"), 25.0, (64, 36))
    for f in frames:
        vw.write(f)
    vw.release()
    out = work / "run"
    process_video(ours, out, fake_detector(cam), batch=4)
    raw = read_jsonl(out / "raw.jsonl", bad_lines="raise")
    cams = read_jsonl(out / "cameras.jsonl", bad_lines="raise")
    no_video = ours.read_bytes().replace(b"vide", b"soun")  # its one track declared a sound track: no video stream
    return [ours.read_bytes(), theirs.read_bytes(), no_video], raw, cams


# ------------------------------------------------------------------------------------------------ targets
@dataclasses.dataclass
class Target:
    """One reader or command: a strategy of cases and the function that runs one in a folder (returns a short
    result; raises one of ``expected`` for a documented rejection)."""

    name: str
    what: str
    strategy: Callable[[Bases], st.SearchStrategy[Case]]
    run: Callable[[Path, Case], str]
    expected: Callable[[], tuple[type[BaseException], ...]] = lambda: ()
    weight: float = 1.0


def _files(**strategies: st.SearchStrategy[bytes]) -> st.SearchStrategy[Case]:
    return st.fixed_dictionaries({"files": st.fixed_dictionaries(strategies)})


def _entry_point() -> Callable[[], Any]:
    """The ``pitchcal`` program users run: the console script of the installed distribution's metadata."""
    from importlib.metadata import entry_points

    (ep,) = entry_points(group="console_scripts", name="pitchcal")
    return ep.load()


def _invoke(args: list[str]) -> tuple[int, str, BaseException | None]:
    """Run the ``pitchcal`` entry point in this process as ``pitchcal ARGS`` would run: (exit code, what it wrote
    to stdout and stderr, the exception that escaped it or None). Nothing on stdin, as from a closed terminal."""
    import contextlib
    import io

    buf = io.StringIO()
    argv, stdin = sys.argv, sys.stdin
    sys.argv, sys.stdin = ["pitchcal", *args], io.StringIO("")
    code: int | str | None = 0
    escaped: BaseException | None = None
    try:
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            _entry_point()()
    except SystemExit as e:
        code = e.code
    except Exception as e:  # noqa: BLE001 - the harness reports it
        code, escaped = 1, e
    finally:
        sys.argv, sys.stdin = argv, stdin
    if isinstance(code, str):  # sys.exit("message"): the message on stderr, exit 1
        buf.write(code + "\n")
        code = 1
    return int(code or 0), buf.getvalue(), escaped


def _cli(args: list[str]) -> str:
    """Run a command in-process; its exit code and error line, or CommandCrash with the traceback's last line."""
    exit_code, text, escaped = _invoke(args)
    if escaped is not None:
        raise CommandCrash(_where(escaped)) from escaped
    if "Traceback" in text:
        raise CommandCrash("traceback in the output: " + text.strip().splitlines()[-1][:200])
    if exit_code not in (0, 1, 2, 3, 74):
        raise CommandCrash(f"undocumented exit code {exit_code}")
    errors = [line for line in text.splitlines() if line.startswith("error")]
    if exit_code == 0:
        return "exit 0"
    reason = errors[-1] if errors else " ".join(text.split())[-160:]
    raise CommandRejected(f"exit {exit_code}: {reason}")


class CommandRejected(Exception):
    """A command ended with a documented non-zero exit code and said why."""


class CommandCrash(Exception):
    """A command raised or printed a traceback."""


def _run_annotation(d: Path, case: Case) -> str:
    from pitchcal.annotations import derive, load_annotation
    from pitchcal.evaluate.ground_truth import scale_annotation

    ann = load_annotation(d / "a.json")
    derived = derive(ann, 960, 540)
    gt = scale_annotation(ann)
    return f"{len(ann)} classes, {len(derived.warnings)} warnings, {len(gt.as_dict())} ground-truth classes"


def _run_camera(d: Path, case: Case) -> str:
    import numpy as np

    from pitchcal.camera import Camera

    cam = Camera.from_json(d / "camera.json")
    uv = cam.pitch_to_image(np.array([[0.0, 0.0, 0.0], [52.5, 34.0, 0.0]]))
    back = Camera.from_json(cam.to_json())
    return f"camera {cam.image_wh}, {int(np.isfinite(uv).all(axis=1).sum())} points seen, round trip {back.image_wh}"


def _run_cameras_jsonl(d: Path, case: Case) -> str:
    from pitchcal.video import read_cameras_jsonl

    return f"{len(read_cameras_jsonl(d / 'cameras.jsonl'))} frames"


def _run_results_jsonl(d: Path, case: Case) -> str:
    from pitchcal.pipeline.runs import done_records, read_records

    (d / "out").mkdir()
    (d / "results.jsonl").replace(d / "out" / "results.jsonl")
    return f"{len(done_records(read_records(d / 'out'), d / 'out', 'k'))} done"


def _run_raw_jsonl(d: Path, case: Case) -> str:
    from pitchcal.camera import Camera
    from pitchcal.video import process_video

    (d / "out").mkdir()
    (d / "raw.jsonl").replace(d / "out" / "raw.jsonl")
    cam = Camera.from_json(DATA / "cameras" / "nbjw_01610.json")
    s = process_video(d / "v.mp4", d / "out", fake_detector(cam), batch=4)
    return f"{s.frames_decoded} frames decoded, {s.frames_resumed} resumed"


def _run_video(d: Path, case: Case) -> str:
    from pitchcal.camera import Camera
    from pitchcal.video import process_video

    cam = Camera.from_json(DATA / "cameras" / "nbjw_01610.json")
    s = process_video(d / case["name"], d / "out", fake_detector(cam), batch=4)
    return f"{s.frames_decoded} frames decoded, {s.with_camera} with a camera" + (", truncated" * s.truncated)


def _run_image(d: Path, case: Case) -> str:
    from pitchcal.pipeline import read_image

    img = read_image(d / case["name"])
    return f"{img.shape[1]}x{img.shape[0]}x{img.shape[2]} {img.dtype}"


def _run_config(d: Path, case: Case) -> str:
    from pitchcal.calibrate import load_solver_config
    from pitchcal.train.line_head import load_line_head_config
    from pitchcal.train.loop import load_config

    kind = case["kind"]
    p = d / "config.yaml"
    if kind == "solver":
        load_solver_config(p)
    elif kind == "default_line_head":
        load_line_head_config(p)
    else:
        load_config(p, "lines" if "lines" in kind else "keypoints")
    return f"{kind} config loaded"


def _run_keypoints(d: Path, case: Case) -> str:
    return _cli(["calibrate-keypoints", "--keypoints", str(d / "kp.jsonl"), "--out", str(d / "out")])


def _run_import(d: Path, case: Case) -> str:
    split = d / "ds" / "valid"
    (split / "images").mkdir(parents=True)
    (split / "labels").mkdir()
    (d / "img.jpg").replace(split / "images" / "frame_1_2.jpg")
    (d / "label.txt").replace(split / "labels" / "frame_1_2.txt")
    (d / "data.yaml").replace(d / "ds" / "data.yaml")
    return _cli(["import-keypoints", str(d / "ds"), "--out", str(d / "out")])


def _run_project(d: Path, case: Case) -> str:
    extra = ["--inverse"] if case["inverse"] else []
    return _cli(["project", "--camera", str(d / "camera.json"), "--points", str(d / "p.csv"),
                 "--out", str(d / "o.csv"), *extra])  # fmt: skip


def _run_minimap(d: Path, case: Case) -> str:
    extra = ["--pixels"] if case["pixels"] else []
    return _cli(["minimap", "--camera", str(d / "camera.json"), "--points", str(d / "p.csv"),
                 "--out", str(d / "m.png"), "--scale", "2", *extra])  # fmt: skip


def _expected_annotation() -> tuple[type[BaseException], ...]:
    from pitchcal.annotations import AnnotationError
    from pitchcal.evaluate.ground_truth import GroundTruthError

    return (AnnotationError, GroundTruthError)


def _expected_camera() -> tuple[type[BaseException], ...]:
    from pitchcal.camera import CameraFormatError

    return (CameraFormatError,)


def _expected_video() -> tuple[type[BaseException], ...]:
    from pitchcal.video import VideoError

    return (VideoError,)


def _expected_config() -> tuple[type[BaseException], ...]:
    import yaml

    return (OSError, ValueError, TypeError, yaml.YAMLError)  # what the commands turn into "bad config: ..."


def _image_case(b: Bases) -> st.SearchStrategy[Case]:
    names = st.sampled_from(["i.png", "i.jpg", "i.bmp", "i.webp", "i"])
    return st.fixed_dictionaries({"name": names, "data": st.sampled_from(b.images).flatmap(mutated)}).map(
        lambda c: {"name": c["name"], "files": {c["name"]: c["data"]}}
    )


def _video_case(b: Bases) -> st.SearchStrategy[Case]:
    data = st.one_of(st.sampled_from(b.videos).flatmap(mutated), st.just(b""), st.binary(max_size=2048))
    return st.fixed_dictionaries({"name": st.sampled_from(["v.mp4", "v.avi", "v.mkv"]), "data": data}).map(
        lambda c: {"name": c["name"], "files": {c["name"]: c["data"]}}
    )


def _config_case(b: Bases) -> st.SearchStrategy[Case]:
    return st.sampled_from(sorted(b.configs)).flatmap(
        lambda k: yaml_bytes(b.configs[k]).map(lambda y: {"kind": k, "files": {"config.yaml": y}})
    )


TARGETS = [
    Target("annotation", "SoccerNet annotation JSON: load_annotation, derive, scale_annotation",
           lambda b: _files(**{"a.json": json_bytes(b.annotation)}), _run_annotation, _expected_annotation),
    Target("camera_json", "camera JSON: Camera.from_json, projection, round trip",
           lambda b: _files(**{"camera.json": json_bytes(b.camera)}), _run_camera, _expected_camera),
    Target("cameras_jsonl", "cameras.jsonl of `pitchcal video`: read_cameras_jsonl",
           lambda b: _files(**{"cameras.jsonl": jsonl_bytes(b.cameras_lines)}), _run_cameras_jsonl),
    Target("results_jsonl", "results.jsonl resume file of `pitchcal calibrate`",
           lambda b: _files(**{"results.jsonl": jsonl_bytes(b.results_lines)}), _run_results_jsonl),
    Target("raw_jsonl", "raw.jsonl resume file of `pitchcal video`: a resumed process_video",
           lambda b: _files(**{"raw.jsonl": jsonl_bytes(b.raw_lines), "v.mp4": st.just(b.videos[0])}),
           _run_raw_jsonl, _expected_video, 0.5),
    Target("keypoints_jsonl", "keypoint JSONL: `pitchcal calibrate-keypoints`",
           lambda b: _files(**{"kp.jsonl": jsonl_bytes([b.keypoint_record])}), _run_keypoints, lambda: (CommandRejected,)),
    Target("yolo_labels", "YOLO/Roboflow label file, image and data.yaml: `pitchcal import-keypoints`",
           lambda b: _files(**{"label.txt": st.one_of(mutated(b.yolo_label), csv_bytes()),
                               "img.jpg": st.one_of(st.just(b.yolo_image), mutated(b.yolo_image)),
                               "data.yaml": yaml_bytes({"names": ["pitch"], "kpt_shape": [32, 3], "nc": 1})}),
           _run_import, lambda: (CommandRejected,), 0.5),
    Target("config", "training / line-head / solver configs: load_config, load_line_head_config, load_solver_config",
           _config_case, _run_config, _expected_config),
    Target("image", "images: the image reader (PNG/JPEG/BMP/WebP, 16-bit, alpha, odd and huge sizes, cut, random)",
           _image_case, _run_image, lambda: (ValueError,), 1.5),
    Target("video", "videos: process_video (cut at random offsets, zero-length, random bytes, no video stream)",
           _video_case, _run_video, _expected_video, 1.5),
    Target("project_csv", "CSV of `pitchcal project` (pixels -> metres and --inverse)",
           lambda b: st.fixed_dictionaries({"inverse": st.booleans(), "files": st.fixed_dictionaries(
               {"p.csv": csv_bytes(), "camera.json": st.just(b.camera_bytes)})}),
           _run_project, lambda: (CommandRejected,)),
    Target("minimap_csv", "CSV of `pitchcal minimap` (one PNG)",
           lambda b: st.fixed_dictionaries({"pixels": st.booleans(), "files": st.fixed_dictionaries(
               {"p.csv": csv_bytes(), "camera.json": st.just(b.camera_bytes)})}),
           _run_minimap, lambda: (CommandRejected,), 0.5),
]  # fmt: skip
BY_NAME = {t.name: t for t in TARGETS}


# ------------------------------------------------------------------------------------------------ running
def _where(e: BaseException) -> str:
    """``Type: message @ file:line`` of the innermost pitchcal frame: one line that names a crash."""
    frames = [f for f in traceback.extract_tb(e.__traceback__) if "pitchcal" in f.filename]
    at = f" @ {Path(frames[-1].filename).name}:{frames[-1].lineno}" if frames else ""
    msg = " ".join(str(e).split())[:160]
    return f"{type(e).__name__}: {msg}{at}"


def run_case(name: str, case: Case, folder: Path) -> tuple[str, str]:
    """Write the case's files into ``folder`` and run it -> (outcome, one-line result or reason)."""
    target = BY_NAME[name]
    for fname, data in case["files"].items():
        (folder / fname).write_bytes(data)
    try:
        return "ok", " ".join(target.run(folder, case).split())[:200]
    except target.expected() as e:
        return "rejected", _first_word_reason(e)
    except Exception as e:  # noqa: BLE001 - what the harness is for
        return "crash", str(e) if isinstance(e, CommandCrash) else _where(e)


def _first_word_reason(e: BaseException) -> str:
    return f"{type(e).__name__}: {' '.join(str(e).split())[:200]}"


def _worker(conn: Any) -> None:
    import logging

    logging.disable(logging.CRITICAL)  # the readers' warnings about bad lines are expected here
    os.environ.setdefault("PITCHCAL_THREADS", "1")
    os.environ["OPENCV_LOG_LEVEL"] = "OFF"
    devnull = os.open(os.devnull, os.O_WRONLY)  # libpng and FFmpeg write their complaints to fd 2
    os.dup2(devnull, 2)
    import cv2

    cv2.setNumThreads(1)
    for name in TARGETS:  # import what the targets need before the clock runs
        with tempfile.TemporaryDirectory() as d:
            try:
                name.expected()
                name.run(Path(d), {"files": {}, "name": "x", "kind": "solver", "inverse": False, "pixels": False})
            except Exception:  # noqa: BLE001, S110 - warming up on nothing fails by design
                pass
    conn.send("ready")
    while True:
        try:
            msg = conn.recv()
        except EOFError:  # the parent is gone
            return
        if msg is None:
            return
        with tempfile.TemporaryDirectory() as d:
            conn.send(run_case(msg[0], msg[1], Path(d)))


class Pool:
    """One worker process that runs cases in-process; a case over ``limit_s`` is a hang: the worker is killed and a
    new one started."""

    def __init__(self, limit_s: float) -> None:
        self.limit_s = limit_s
        self.proc: Any = None
        self.conn: Any = None

    def _start(self) -> None:
        ctx = mp.get_context("spawn")  # a fork would copy the locks of this process's threads (OpenCV, pools)
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child,), daemon=True)
        self.proc.start()
        if not self.conn.poll(600) or self.conn.recv() != "ready":
            raise RuntimeError("fuzz worker did not start")

    def run(self, name: str, case: Case) -> tuple[str, str, float]:
        if self.proc is None or not self.proc.is_alive():
            self._start()
        t0 = time.perf_counter()
        self.conn.send((name, case))
        ok = self.conn.poll(self.limit_s)
        dt = time.perf_counter() - t0
        if ok:
            try:
                outcome, text = self.conn.recv()
                return outcome, text, dt
            except EOFError:
                pass
        code = self.proc.exitcode
        self.close(kill=True)
        if ok or code is not None:
            return "crash", f"worker died (exit {code})", dt
        return "hang", f"over {self.limit_s:g} s", dt

    def close(self, kill: bool = False) -> None:
        if self.proc is None:
            return
        if kill:
            self.proc.kill()
        else:
            try:
                self.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        self.proc.join(10)
        self.proc = None


@dataclasses.dataclass
class Record:
    target: str
    outcome: str
    text: str
    seconds: float
    case: Case


def fuzz(n_cases: int, seed_: int = 0, limit_s: float = 20.0, targets: list[str] | None = None,
         progress: bool = False) -> list[Record]:  # fmt: skip
    """``n_cases`` cases over ``targets`` (default: all, shared by weight), each generated by Hypothesis from
    ``seed_``: the record of every one (the property is checked by the caller, so that every case is counted)."""
    chosen = [BY_NAME[t] for t in targets] if targets else TARGETS
    total_w = sum(t.weight for t in chosen)
    shares = [max(1, round(n_cases * t.weight / total_w)) for t in chosen]
    shares[-1] = max(1, n_cases - sum(shares[:-1]))
    records: list[Record] = []
    pool = Pool(limit_s)
    with tempfile.TemporaryDirectory() as work:
        bases = make_bases(Path(work))
        try:
            for target, share in zip(chosen, shares, strict=True):
                _fuzz_target(target, share, bases, pool, seed_, records, progress)
        finally:
            pool.close()
    return records


def _fuzz_target(target: Target, share: int, bases: Bases, pool: Pool, seed_: int, records: list[Record],
                 progress: bool) -> None:  # fmt: skip
    start = len(records)

    @seed(seed_ + zlib.crc32(target.name.encode()))
    @settings(max_examples=share, database=None, deadline=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(target.strategy(bases))
    def drive(case: Case) -> None:
        if len(records) - start >= share:
            return
        outcome, text, dt = pool.run(target.name, case)
        records.append(Record(target.name, outcome, text, dt, case))

    t0 = time.perf_counter()
    drive()
    if progress:
        got = Counter(r.outcome for r in records[start:])
        print(f"{target.name:16s} {len(records) - start:6d} cases {time.perf_counter() - t0:7.1f} s  {dict(got)}",
              file=sys.stderr, flush=True)  # fmt: skip


# ------------------------------------------------------------------------------------------------ report
def report(records: list[Record], n_asked: int, seed_: int, limit_s: float, seconds: float) -> str:
    by = {t.name: [r for r in records if r.target == t.name] for t in TARGETS}
    lines = [
        "# Fuzzing every reader and command input",
        "",
        f"`python bench/fuzz.py --cases {n_asked} --seed {seed_}` (per-case limit {limit_s:g} s, one worker "
        f"process, PITCHCAL_THREADS=1): {len(records)} cases in {seconds:.0f} s on {os.cpu_count()} CPUs "
        f"(load average {os.getloadavg()[0]:.0f} at the end).",
        "",
        "| target | what | cases | ok | rejected | crash | hang | median ms | max ms |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for t in TARGETS:
        rs = by[t.name]
        if not rs:
            continue
        c = Counter(r.outcome for r in rs)
        ms = sorted(r.seconds * 1000 for r in rs)
        lines.append(f"| {t.name} | {t.what} | {len(rs)} | " + " | ".join(str(c[o]) for o in OUTCOMES)
                     + f" | {ms[len(ms) // 2]:.0f} | {ms[-1]:.0f} |")  # fmt: skip
    c = Counter(r.outcome for r in records)
    lines.append(f"| **all** | | **{len(records)}** | " + " | ".join(f"**{c[o]}**" for o in OUTCOMES) + " | | |")
    bad = [r for r in records if r.outcome in ("crash", "hang")]
    lines += ["", f"Every case is accounted for: {len(records)} recorded = {sum(len(v) for v in by.values())} over "
              "the targets; each ends with a result or a one-line reason.", ""]  # fmt: skip
    if bad:
        lines += ["## Crashes and hangs", ""]
        for (tname, text), n in Counter((r.target, r.text) for r in bad).most_common(30):
            lines.append(f"- {tname} ({n}x): `{text}`")
        lines.append("")
    lines += ["## Most common rejections (the one-line reasons users see)", ""]
    rej = Counter((r.target, r.text[:110]) for r in records if r.outcome == "rejected")
    for (tname, text), n in rej.most_common(25):
        lines.append(f"- {tname} ({n}x): {text.strip()}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit", type=float, default=20.0, help="per-case time limit (s)")
    ap.add_argument("--targets", nargs="*", choices=sorted(BY_NAME), default=None)
    ap.add_argument("--report", type=Path, default=ROOT / "bench" / "results" / "fuzz.md")
    ap.add_argument("--save-failures", type=Path, default=None, help="folder for the files of each crash/hang")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    records = fuzz(a.cases, a.seed, a.limit, a.targets, progress=True)
    seconds = time.perf_counter() - t0
    text = report(records, a.cases, a.seed, a.limit, seconds)
    a.report.parent.mkdir(parents=True, exist_ok=True)
    a.report.write_text(text)
    print(text)
    bad = [r for r in records if r.outcome in ("crash", "hang")]
    if a.save_failures is not None:
        for i, r in enumerate(bad):
            d = a.save_failures / f"{i:03d}_{r.target}"
            d.mkdir(parents=True, exist_ok=True)
            for fname, data in r.case["files"].items():
                (d / fname).write_bytes(data)
            (d / "outcome.txt").write_text(f"{r.outcome}: {r.text}\n{json.dumps({k: v for k, v in r.case.items() if k != 'files'})}\n")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
