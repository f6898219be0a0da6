"""How every benchmark and reproduction command hands over its Markdown report."""

from __future__ import annotations

import sys
from pathlib import Path


def emit(report: str, output: str | None) -> None:
    """Print the report, and also write it to `output` (the copy kept in docs/) if given."""
    sys.stdout.write(report)
    if output:
        Path(output).write_text(report, encoding="utf-8")
