"""CLI commands (to be filled in by the owning module)."""

from __future__ import annotations

from pitchcal.cli.app import app  # noqa: F401
