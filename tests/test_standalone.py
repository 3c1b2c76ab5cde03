"""The repository stands alone: no code or document points at design notes that are not in it."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Built from parts so that this file does not match itself.
OUTSIDE = re.compile("|".join([r"DESI" r"GN(\.md)?\b", r"STY" r"LE\.md", r"(\.\./)?sha" r"red/"]))
TEXT = (".py", ".md", ".toml", ".yaml", ".yml", ".json5", ".sh", ".service", ".txt", ".cfg", ".ini")


def tracked_text_files() -> list[Path]:
    """Every file git tracks (or would add) under the repository, that is text we write."""
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout.split()
    return [ROOT / p for p in out if p.endswith(TEXT) or Path(p).name in ("Makefile",)]


def test_no_file_points_outside_the_repository():
    files = tracked_text_files()
    assert any(f.name == "ARCHITECTURE.md" for f in files)
    hits = [
        f"{f.relative_to(ROOT)}:{n}: {line.strip()}"
        for f in files if f.exists()
        for n, line in enumerate(f.read_text(encoding="utf-8", errors="replace").splitlines(), 1)
        if OUTSIDE.search(line)
    ]
    assert not hits, "\n".join(hits)
