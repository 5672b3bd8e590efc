"""The hand-written end of a results file, kept when a benchmark writes the file again."""

from __future__ import annotations

from pathlib import Path
from typing import Final

NOTES: Final = "## Notes"  # a results file's hand-written sections start at its first such heading


def hand_notes(path: Path) -> str:
    """Everything from the first ``## Notes`` heading of ``path`` on ("" if none or no file)."""
    old = path.read_text() if path.exists() else ""
    return old[old.index(NOTES) :] if NOTES in old else ""
