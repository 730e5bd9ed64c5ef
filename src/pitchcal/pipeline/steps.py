"""Work in steps: a generator that yields the work it must wait for, so that its driver decides where that work
runs (:func:`run_steps` in the calling thread; :func:`pitchcal.run.staged_map` in a thread of its own, beside the
next item's steps)."""

from __future__ import annotations

from collections.abc import Callable, Generator
from typing import Any, TypeVar

__all__ = ["Steps", "run_steps", "send_outcome"]

R = TypeVar("R")

Steps = Generator[Callable[[], Any], Any, R]
"""A generator that yields callables (work outside the GIL: a model pass), is sent each one's value (or has its
exception thrown in) and returns its result."""


def send_outcome(steps: Steps[R], call: Callable[[], Any]) -> Callable[[], Any]:
    """Send ``steps`` the outcome of the work it waited for, ``call()`` (its value, or its exception thrown in) ->
    the next work it yields; raises StopIteration, with the steps' result, when they return."""
    try:
        value = call()
    except Exception as e:  # noqa: BLE001 - handed to the generator, which may handle it
        return steps.throw(e)
    return steps.send(value)


def run_steps(steps: Steps[R]) -> R:
    """Drive ``steps`` in this thread: each callable it yields is called here and its outcome sent back."""
    try:
        work = next(steps)
        while True:
            work = send_outcome(steps, work)
    except StopIteration as stop:
        return stop.value
