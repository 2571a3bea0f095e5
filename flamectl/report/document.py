"""The report as a value: what every output (HTML, Markdown, CSV, JSON) renders.

Its own module so that the renderers (:mod:`.html`, :mod:`.markdown`) and the assembler
(:mod:`.build`) all import it from below, and not each other (no import cycle).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from flamectl.report import figures as fig
from flamectl.report.collect import Inputs, Skipped
from flamectl.report.tables import TableOne, TableTwo


@dataclass(eq=False)
class Report:
    """Everything the page shows, and where it was written."""

    inputs: Inputs
    table1: TableOne
    table2: TableTwo
    figures: list[fig.FigureFile] = field(default_factory=list)
    out: Path | None = None
    written: list[Path] = field(default_factory=list)
    created: str = ""

    @property
    def skipped(self) -> list[Skipped]:
        return self.inputs.skipped
