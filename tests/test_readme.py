"""The README runs as written: every ```python block executes, and the command table matches the CLI."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PLAYERS_DOC = ROOT / "docs" / "players.md"


def python_blocks(text: str) -> list[str]:
    """The code of every fenced ```python block, in order."""
    return re.findall(r"^```python[^\n]*\n(.*?)^```", text, flags=re.S | re.M)


def readme_blocks() -> list[str]:
    """The README's python blocks that run here: the video-to-metres example's run in docs/players.md's test, in
    the folder that example makes (tests/test_docs_players.py checks that they are that page's own blocks)."""
    players = PLAYERS_DOC.read_text() if PLAYERS_DOC.is_file() else ""
    return [b for b in python_blocks(README.read_text()) if b not in players]


def table_rows(text: str) -> list[str]:
    """The first cell of each row of the README's command table (`pitchcal CMD ...`)."""
    return re.findall(r"^\| `(pitchcal [^|]*?(?:\\\|[^|]*?)*)` \|", text, flags=re.M)


def test_python_blocks_are_found() -> None:
    blocks = python_blocks(README.read_text())
    assert blocks, "the README has no python block"
    assert any("pitchcal.Calibrator()" in b for b in blocks)
    assert python_blocks("text\n```python\nx = 1\n```\nmore\n```bash\nls\n```\n") == ["x = 1\n"]


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(readme_blocks())))
def test_readme_python_block_runs(index: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each block runs from the repository root on the files the repo ships (no NameError, no wrong call)."""
    code = readme_blocks()[index]
    monkeypatch.chdir(ROOT)
    ns: dict[str, Any] = {"__name__": f"readme_block_{index}"}
    exec(compile(code, f"README.md python block {index + 1}", "exec"), ns)  # noqa: S102 - the docs under test
    if "cal" in ns and "many" in ns:  # the Python API block: one image -> one result, a list -> a list
        from pitchcal.pipeline import ImageResult

        assert isinstance(ns["one"], ImageResult) and not str(ns["one"].reason or "").startswith(
            "INVALID_INPUT"
        )
        assert isinstance(ns["many"], list) and len(ns["many"]) == 2
        assert all(isinstance(r, ImageResult) and r.keypoints is not None for r in ns["many"])


def _command(name: str) -> Any:
    import typer

    from pitchcal.cli import app

    group = typer.main.get_command(app)
    return group.commands[name]  # type: ignore[attr-defined]


def test_command_table_names_every_required_option_and_no_unknown_flag() -> None:
    rows = table_rows(README.read_text())
    assert len(rows) >= 10, rows
    for row in rows:
        name = row.split()[1]
        cmd = _command(name)
        opts = {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)}
        flags = set(re.findall(r"(?<![\w-])(--?[a-zA-Z][\w-]*)", row))
        for p in cmd.params:
            if p.required and p.param_type_name == "option":
                assert flags & set(p.opts), f"README row {row!r} lacks the required {p.opts[0]}"
        for flag in flags:
            assert flag in opts, f"README row {row!r}: {name} has no option {flag}"


def test_default_config_quotes_the_readme_score() -> None:
    """The embedded model's config quotes the held-out Score the README gives."""
    readme = README.read_text()
    m = re.search(r"\*\*Score (0\.\d+)\*\*, Acc@5", readme)
    assert m, "the README's embedded-model Score is not found"
    config = (ROOT / "configs" / "default_keypoints.yaml").read_text()
    quoted = re.findall(r"Score (0\.\d{3})", config)
    assert quoted and quoted[0] == m.group(1), (quoted, m.group(1))


def test_layout_names_every_module_and_package() -> None:
    """The README's "Layout" block lists each module and subpackage of src/pitchcal (a new one gets a line)."""
    text = README.read_text()
    m = re.search(r"^## Layout[^\n]*\n+(?:<!--[^\n]*-->\n)?```\n(.*?)^```", text, flags=re.S | re.M)
    assert m, "the README has no Layout block"
    listed = set(re.findall(r"^  ([a-z_0-9]+(?:\.py|/))", m.group(1), flags=re.M))
    pkg = ROOT / "src" / "pitchcal"
    present = {p.name for p in pkg.glob("*.py") if p.name != "__init__.py"}
    present |= {f"{p.name}/" for p in pkg.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert present - listed == set(), f"not in the README's Layout: {sorted(present - listed)}"
    assert listed - present == set(), f"in the Layout but not in src/pitchcal: {sorted(listed - present)}"


def test_nothing_but_the_command_line_imports_cli() -> None:
    """DESIGN.md: only cli/ and __main__.py import pitchcal.cli; benches run the program users run
    (``python -m pitchcal``, or the console script's entry point) and the library everything else."""
    importers = [p.relative_to(ROOT).as_posix() for d in ("src", "bench") for p in (ROOT / d).rglob("*.py")
                 if re.search(r"^\s*(from pitchcal\.cli\b|import pitchcal\.cli\b|from pitchcal import cli\b)",
                              p.read_text(), flags=re.M)]  # fmt: skip
    assert sorted(importers) == ["src/pitchcal/__main__.py"] + sorted(
        i for i in importers if i.startswith("src/pitchcal/cli/")
    ), importers
    assert not any("pitchcal.cli" in p.read_text() for p in (ROOT / "bench").glob("*.py"))
