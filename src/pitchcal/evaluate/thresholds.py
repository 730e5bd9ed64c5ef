"""The metric's pixel thresholds: the defaults, the Score's 5 px, the ``acc@t`` key suffix, validation."""

from __future__ import annotations

import math
from collections.abc import Iterable

DEFAULT_THRESHOLDS: tuple[float, ...] = (5.0, 10.0, 20.0)
SCORE_THRESHOLD = 5.0
"""The challenge Score is completeness x Acc@5; 5 px is therefore always evaluated."""


def threshold_key(t: float) -> str:
    """``5.0 -> "5"``, ``2.5 -> "2.5"``: the suffix of the ``acc@t`` keys.

    >>> threshold_key(5.0), threshold_key(2.5)
    ('5', '2.5')
    """
    return str(int(t)) if float(t).is_integer() else repr(float(t))


def normalise_thresholds(thresholds: Iterable[float] | None) -> tuple[float, ...]:
    """Sorted unique positive thresholds, always including 5 px (the Score's).

    >>> normalise_thresholds([20, 10])
    (5.0, 10.0, 20.0)
    """
    ts = {float(t) for t in (thresholds or DEFAULT_THRESHOLDS)}
    bad = [t for t in ts if not (t > 0 and math.isfinite(t))]
    if bad:
        raise ValueError(f"thresholds must be positive pixels, got {sorted(bad)}")
    ts.add(SCORE_THRESHOLD)
    return tuple(sorted(ts))
