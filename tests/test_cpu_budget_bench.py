"""``bench/cpu_budget.py``: every stage is timed, the profile's shares add up, and the floor follows from the rows."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.mark.slow
def test_budget_table_has_every_stage_and_a_floor_from_them(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sys.path.insert(0, str(BENCH))
    try:
        import cpu_budget
    finally:
        sys.path.remove(str(BENCH))
    out = tmp_path / "budget.md"
    monkeypatch.setattr(sys, "argv", ["cpu_budget.py", "--frames", "4", "--rounds", "1", "--markdown", str(out)])
    assert cpu_budget.main() == 0
    text = out.read_text()
    rows = {m[0]: (float(m[1]), float(m[2])) for m in re.findall(r"^\| ([^|]+?) \| ([\d.]+) \| ([\d.]+) \|", text, re.M)}
    for t, b in ((1, 1), (1, 4), (1, 8), (2, 1), (2, 4), (2, 8)):
        assert f"model pass, {t} thread{'s' if t > 1 else ''}, batch {b}" in rows
    assert "solver (calibration + image refinement), 4 frames" in rows
    assert all(wall > 0 and cpu > 0 for wall, cpu in rows.values())
    shares = [float(s) for s in re.findall(r"^\| \w+ \| ([\d.]+)% \|$", text, re.M)]
    assert shares and sum(shares) <= 100.5 and shares == sorted(shares, reverse=True)
    backbone, rest = map(float, re.search(r"backbone ([\d.]+)%.*?\) ([\d.]+)% of the kernel", text).groups())
    assert abs(backbone + rest - 100) < 0.2
    cpus = int(re.search(r"machine: (\d+) CPUs", text)[1])
    others = sum(rows[k][1] for k in rows if not k.startswith("model pass"))
    for t, key in ((2, "model pass, 2 threads, batch 4"), (1, "model pass, 1 thread, batch 4")):
        per = rows[key][1] + others
        line = re.search(rf"with {t}-thread model passes: .*? = ([\d.]+) CPU ms a frame: at best ([\d.]+)", text)
        assert line is not None
        assert float(line[1]) == pytest.approx(per, abs=0.2)
        assert float(line[2]) == pytest.approx(1000 * cpus / per, rel=0.01)
