"""Lazy attributes of a package (as scikit-image's ``lazy_loader.attach``): a name is imported from its module on
first use, so ``import pitchcal`` and the CLI's start-up load numpy only, and OpenCV, SciPy and ONNX Runtime
come with the first call that needs them."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["attach"]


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
