"""Figures of finished results: one flight (flight.py), in one style (style.py).

Importing this package is light; matplotlib loads when a figure is drawn.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

FIGURE_FORMATS = ("png", "pdf", "svg")


def parse_figure_formats(text: str) -> tuple[str, ...]:
    """`--figure-format png,pdf,svg` as a tuple; ValueError naming the allowed values."""
    from quadsmc.results import parse_choices

    return parse_choices(text, FIGURE_FORMATS, "--figure-format")


def make_figures(result: Any, folder: str | Path, formats: tuple[str, ...] = ("png",),
                 processes: int = 1) -> list[Path]:
    """Write a flight's figures into `folder` in each of `formats` (FIGURE_FORMATS), drawn by
    `processes` forked processes; returns their paths (plots/flight.py says what each shows)."""
    from quadsmc.plots.flight import make_figures as draw

    return draw(result, folder, formats, processes)


__all__ = ["FIGURE_FORMATS", "make_figures", "parse_figure_formats"]
