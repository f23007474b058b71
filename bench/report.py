"""Benchmarks write their current figures into docs/benchmarks.md, each into its own marked section
(``<!-- bench:NAME -->`` ... ``<!-- /bench:NAME -->``), with the command, the machine and the date."""

from __future__ import annotations

import datetime
import os
import platform
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def machine() -> str:
    return (f"{platform.node()}: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}")


def write_section(name: str, title: str, command: str, lines: list[str], doc: Path = DOC) -> None:
    """Replace section ``name`` (appended if new) with ``lines`` under a header naming how it was made."""
    begin, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    body = [begin, f"**{title}** (`{command}`, {machine()}, {datetime.date.today().isoformat()}):", "",
            *lines, end]
    text = doc.read_text() if doc.exists() else "# Measured figures\n"
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        text = head + "\n".join(body) + rest.split(end, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + "\n".join(body) + "\n"
    doc.write_text(text)
