"""What every bench script does with its result lines: print them and, when asked, write them as markdown."""

from __future__ import annotations

from pathlib import Path


def emit(lines: list[str], markdown: Path | None) -> None:
    """Print the lines; also write them to ``markdown`` (the bench/results/ tables) when given."""
    text = "\n".join(lines)
    print(text)
    if markdown is not None:
        markdown.write_text(text + "\n")
