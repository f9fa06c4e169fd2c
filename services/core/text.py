"""Small helpers for the command-line tools' output."""

from __future__ import annotations

import sys


def write_text(output: str, text: str) -> None:
    """Write ``text`` to the file ``output``, or to stdout when it is ``-``."""
    if output == "-":
        sys.stdout.write(text)
    else:
        with open(output, "w", encoding="utf-8") as f:
            f.write(text)
