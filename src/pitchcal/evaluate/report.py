"""The results table of the SoccerNet metric, as the official script prints it (rich), for the CLI and the demo."""

from __future__ import annotations

from pitchcal.evaluate.summary import Summary

__all__ = ["percent", "print_summary"]


def percent(x: float | None, pct: bool = True) -> str:
    """A fraction as a percentage for a table (``-`` for None; ``pct=False``: four decimals)."""
    if x is None:
        return "-"
    return f"{100 * x:.2f}%" if pct else f"{x:.4f}"


def print_summary(summary: Summary, title: str, errors_in: str | None = "--json") -> None:
    """The results table (what the official script prints), then the errors (``errors_in``: the option whose
    file lists them all, None when no such file is written)."""
    from rich.console import Console
    from rich.table import Table

    from pitchcal.evaluate import SCORE_THRESHOLD, threshold_key

    console = Console()
    table = Table(title=title)
    table.add_column("threshold", justify="right")
    table.add_column("Acc@t", justify="right")
    table.add_column("completeness x Acc@t", justify="right")
    table.add_column("precision", justify="right")
    table.add_column("recall", justify="right")
    for t in summary.thresholds:
        acc = summary.accuracy[t]
        combined = None if acc is None else summary.completeness * acc
        name = f"{threshold_key(t)} px" + (" (Score)" if t == SCORE_THRESHOLD else "")
        table.add_row(name, percent(acc), percent(combined), percent(summary.precision[t]), percent(summary.recall[t]))
    console.print(table)
    console.print(
        f"frames {summary.frames}, predicted {summary.predicted}, completeness {summary.completeness:.4f}, "
        f"[bold]Score {percent(summary.score, pct=False)}[/bold] (completeness x Acc@5)"
    )
    if summary.errors:
        where = f" (all listed in {errors_in})" if errors_in else ""
        console.print(f"[yellow]{len(summary.errors)} frame(s) with errors[/yellow]{where}:")
        for e in summary.errors[:10]:
            console.print(f"  {e['id']}: {e['error']}", markup=False)
        if len(summary.errors) > 10:
            console.print(f"  ... and {len(summary.errors) - 10} more")
    if summary.warnings:
        console.print(f"[yellow]{len(summary.warnings)} warning(s)[/yellow], e.g. {summary.warnings[0]['id']}: "
                      f"{summary.warnings[0]['warning']}", markup=False)  # fmt: skip
