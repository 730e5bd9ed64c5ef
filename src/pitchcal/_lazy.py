"""Lazy attributes of a package (as scikit-image's ``lazy_loader.attach``): a name is imported from its module on
first use, so ``import pitchcal`` and the CLI's start-up load numpy only, and OpenCV, SciPy and ONNX Runtime
come with the first call that needs them."""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["attach", "prefetch"]


def attach(package: str, where: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``: ``where`` maps each lazy name to its module (absolute, or
    relative to ``package`` with a leading dot). A loaded name is cached in the package's namespace."""

    def __getattr__(name: str) -> Any:
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(where[name], package), name)
        setattr(importlib.import_module(package), name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(importlib.import_module(package)), *where})

    return __getattr__, __dir__


def prefetch(*modules: str) -> threading.Thread:
    """Import ``modules`` in a daemon thread, so that their import overlaps work that releases the GIL (the
    model's first pass): a Calibrator's first calibration needs SciPy's optimiser (0.4 s to import on this
    project's CPU), which no module imports at its top. A module missing here fails later, where it is used."""

    def load() -> None:
        for name in modules:
            try:
                importlib.import_module(name)
            except ImportError:
                return

    thread = threading.Thread(target=load, name="pitchcal-prefetch", daemon=True)
    thread.start()
    return thread
