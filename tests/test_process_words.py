"""Tracked text speaks of the software, not of how, when or on which machine the work on it was done.

History lives in ``docs/decisions/`` and ``CHANGELOG.md`` as what changed and why, with the commit;
who ran what, when and on which machine is not something a reader of the code or the docs can use.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# each pattern is a way of naming the organisation of the work rather than the software
PROCESS_WORDS = re.compile(
    r"\bissues? #?\d+"  # numbered work items
    r"|\bissue \""
    r"|\btickets?\b"
    r"|\b(this|that|last|previous|next|later|earlier|whose) stops?\b"  # the work's episodes
    r"|\bstop \d+\b"
    r"|\brounds? of work\b"
    r"|\bVMs?\b"  # the machines of past runs
    r"|\b(this|a|one|earlier|previous|later|last|each) sessions?\b"
    r"|\bworktrees?\b"
    r"|\boutside the repo",
    re.IGNORECASE,
)


def tracked_text_files() -> list[Path]:
    """Every tracked text file but this one, which has to spell the phrases out."""
    names = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout.split("\0")
    files = []
    for name in filter(None, names):
        path = ROOT / name
        if not path.is_file() or path == Path(__file__).resolve():  # deleted, not yet committed; or this file
            continue
        data = path.read_bytes()
        if b"\0" not in data[:8192]:
            files.append(path)
    return files


def test_pattern_catches_process_words() -> None:
    for phrase in ("see issue 22", "this stop measured", "on this VM", "a later stop", "the worktree"):
        assert PROCESS_WORDS.search(phrase), phrase
    for phrase in ("the robot comes to a stop", "a JSON round trip", "the stop speed", "issue a twist"):
        assert not PROCESS_WORDS.search(phrase), phrase


def test_tracked_text_has_no_process_words() -> None:
    hits = []
    for path in tracked_text_files():
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
            match = PROCESS_WORDS.search(line)
            if match:
                hits.append(f"{path.relative_to(ROOT)}:{number}: {match.group(0)!r} in {line.strip()[:100]}")
    assert not hits, (
        f"{len(hits)} lines name the work's organisation instead of the software "
        "(say what the code does and why; history goes to docs/decisions/ and CHANGELOG.md):\n"
        + "\n".join(hits[:60])
    )
