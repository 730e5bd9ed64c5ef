"""Work in steps: a generator that yields the work it must wait for, so that its driver decides where that work
runs (:func:`run_steps` in the calling thread; :func:`pitchcal.run.staged_map` in a thread of its own, beside the
next item's steps)."""

from __future__ import annotations

from collections.abc import Callable, Generator
from typing import Any, TypeVar

__all__ = ["Steps", "run_steps"]

R = TypeVar("R")

Steps = Generator[Callable[[], Any], Any, R]
"""A generator that yields callables (work outside the GIL: a model pass), is sent each one's value (or has its
exception thrown in) and returns its result."""


def run_steps(steps: Steps[R]) -> R:
    """Drive ``steps`` in this thread: each callable it yields is called here and its value sent back."""
    try:
        work = next(steps)
        while True:
            try:
                value = work()
            except Exception as e:  # noqa: BLE001 - handed to the generator, which may handle it
                work = steps.throw(e)
            else:
                work = steps.send(value)
    except StopIteration as stop:
        return stop.value
