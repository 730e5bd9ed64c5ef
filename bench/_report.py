"""What every bench script does with its result lines: print them and, when asked, write them as markdown; the
median rate of repeated timed runs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def emit(lines: list[str], markdown: Path | None) -> None:
    """Print the lines; also write them to ``markdown`` (the bench/results/ tables) when given."""
    text = "\n".join(lines)
    print(text)
    if markdown is not None:
        markdown.write_text(text + "\n")


def median_rate(runs: Sequence[tuple[float, float]]) -> tuple[float, str]:
    """(items, seconds) of repeated runs -> the lower median of their rates (items/s: no run is favoured) and
    every run's rate, sorted, as the tables print them (``"1.52, 1.61"``)."""
    rates = sorted(n / wall for n, wall in runs)
    return rates[(len(rates) - 1) // 2], ", ".join(f"{x:.2f}" for x in rates)


def speed_rows(runs: Mapping[Any, Sequence[tuple[float, float]]]) -> list[tuple[Any, float, float, float, float, str]]:
    """Per setting (a worker count), the (items, seconds) of its repeated runs -> (setting, items of its first
    run, seconds of its median run, items/s of that run, that over the first setting's, each run's items/s)."""
    rows = []
    for key, rs in runs.items():
        med, each = median_rate(rs)
        n = rs[0][0]
        rows.append((key, n, n / med, each))
    base = rows[0][1] / rows[0][2]
    return [(key, n, wall, n / wall, n / wall / base, each) for key, n, wall, each in rows]
