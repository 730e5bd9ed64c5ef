"""The core install runs inference without torch: the Python Calibrator and `pitchcal calibrate` on an image with
torch (and the other training-only packages) unimportable, and a one-line error for a command that needs them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import pytest

BLOCK = textwrap.dedent(
    """
    import sys

    class _Block:  # what a machine without the pitchcal[train] extra has: these imports fail
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("torch", "torchvision", "safetensors", "onnx"):
                raise ImportError(f"No module named {name!r} (blocked)")
            return None

    sys.meta_path.insert(0, _Block())
    """
)


def _run(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", BLOCK + textwrap.dedent(code), *args], capture_output=True,
                          text=True, timeout=300, check=False)  # fmt: skip


@pytest.fixture(scope="module")
def frame(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pitchcal.synth import render_frame

    path = tmp_path_factory.mktemp("frame") / "f.png"
    cv2.imwrite(str(path), render_frame(990001, 2).image)
    return path


@pytest.mark.slow
def test_the_calibrator_and_the_cli_run_without_torch(frame: Path, tmp_path: Path) -> None:
    res = _run(
        """
        import json, sys
        import pitchcal
        cal = pitchcal.Calibrator()
        r = cal.calibrate(sys.argv[1])
        assert "torch" not in sys.modules and "safetensors" not in sys.modules
        print(json.dumps({"found": r.camera is not None, "backend": cal.backend, "confidence": r.confidence}))
        """,
        str(frame),
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["found"] and out["backend"] == "onnx" and out["confidence"] > 0.5
    res = _run(
        """
        import sys
        from pitchcal.cli import main
        sys.argv = ["pitchcal", *sys.argv[1:]]
        try:
            main()
        finally:
            assert "torch" not in sys.modules
        """,
        "calibrate", str(frame), "--out", str(tmp_path / "out"), "--precision", "int8",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "out" / "camera_f.json").is_file()
    assert "1 of 1 images calibrated" in res.stdout


@pytest.mark.parametrize("args", [["train", "keypoints", "--data", "synthetic", "--out", "x"],
                                  ["export-onnx", "w.safetensors", "--out", "w.onnx"]])  # fmt: skip
def test_a_torch_command_without_torch_is_one_line(args: list[str], tmp_path: Path) -> None:
    res = _run(
        """
        import sys
        from pitchcal.cli import main
        sys.argv = ["pitchcal", *sys.argv[1:]]
        main()
        """,
        *args,
    )
    assert res.returncode == 1, res.stderr
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "pitchcal[train]" in lines[0] and "Traceback" not in res.stderr


def test_import_pitchcal_loads_no_heavy_module() -> None:
    """``import pitchcal`` and the CLI's start-up load numpy only: SciPy, OpenCV and ONNX Runtime come with the
    first command that uses them."""
    res = _run(
        """
        import sys
        import pitchcal, pitchcal.cli
        print(",".join(m for m in ("scipy", "cv2", "onnxruntime", "torch", "matplotlib") if m in sys.modules))
        """
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == ""


@pytest.mark.parametrize(
    ("argv", "env", "threads"),
    [(["calibrate"], None, 1), (["train"], None, 0), (["-v", "train"], None, 0), (["video"], "2", 2)],
)
def test_the_command_line_starts_with_one_blas_thread_but_for_torch_commands_and_the_users_setting(
    argv: list[str], env: str | None, threads: int
) -> None:
    """A ``pitchcal`` process (numpy not loaded yet) gets one OpenBLAS thread, so that no idle BLAS threads spin at
    its start; the torch commands keep OpenBLAS's default (one per CPU; 0 here) and a user's
    ``OPENBLAS_NUM_THREADS`` stays."""
    environ = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if env is not None:
        environ["OPENBLAS_NUM_THREADS"] = env
    code = textwrap.dedent(
        """
        import os
        import pitchcal.cli
        from threadpoolctl import threadpool_info
        print(os.environ.get("OPENBLAS_NUM_THREADS"), *(i["num_threads"] for i in threadpool_info()
                                                        if i["internal_api"] == "openblas"))
        """
    )
    res = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120,
                         check=False, env=environ)  # fmt: skip
    assert res.returncode == 0, res.stderr
    setting, *blas = res.stdout.split()
    assert setting == ("1" if threads == 1 else str(env))
    assert blas  # numpy's OpenBLAS, loaded by the CLI
    assert all(int(b) == threads for b in blas) if threads else setting == "None"


def test_the_script_freezes_its_objects_when_the_command_ends() -> None:
    """``pitchcal.cli.main`` (the script) freezes the process's objects once its command ends, also when it exits
    with an error code, so that the interpreter's final garbage collections have nothing to traverse; ``app``,
    which the tests and other programs call in their own processes, does not."""
    res = _run(
        """
        import gc, sys
        from pitchcal.cli import app, main
        for run in (lambda: app(["--help"]), main):
            sys.argv = ["pitchcal", "calibrate"]  # no input: exit code 2 from main
            try:
                run()
            except SystemExit as e:
                print("exit", e.code, gc.get_freeze_count() > 0)
        """
    )
    assert res.returncode == 0, res.stderr
    ends = [line.split()[1:] for line in res.stdout.splitlines() if line.startswith("exit ")]
    assert ends == [["0", "False"], ["2", "True"]]


def test_the_heatmap_codecs_decode_without_torch() -> None:
    """The codecs live in ``pitchcal.models`` beside the torch networks; the package loads its names lazily, so
    inference's numpy decoding imports no torch."""
    res = _run(
        """
        import sys
        import numpy as np
        from pitchcal.models import KeypointCodec
        from pitchcal.models.heatmaps import CodecConfig
        maps = np.zeros((1, 58, 20, 30), np.float32)
        maps[0, 3, 5, 7] = 1.0
        pts, conf = KeypointCodec(CodecConfig(stride=2, refine="none")).decode(maps)
        assert "torch" not in sys.modules
        print(pts[0, 3].tolist(), float(conf[0, 3]))
        """
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[14.5, 10.5] 1.0"
