"""The project speaks of what it does, not of how it was made.

No tracked ``*.py``, ``*.md`` or ``*.toml`` file names a round of work or a ticket number (the
words of :data:`WORDS`). Allowed are pytest's own fixture-scope words (:data:`ALLOWED`). This
file spells the words in pieces so that it passes its own check.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SESS, ISSUE = "sess" + "ion", "iss" + "ue"
WORDS = re.compile(rf"\b{SESS}s?\b|{ISSUE} [0-9]", re.I)
ALLOWED = re.compile(rf"""scope\s*=\s*["']{SESS}["']|pytest\.{SESS.title()}\b"""
                     rf"|\b{SESS}(start|finish)\b")


def history_words(text: str) -> list[tuple[int, str]]:
    """``(line number, line)`` of every line with one of :data:`WORDS`."""
    hits = []
    for n, line in enumerate(text.splitlines(), 1):
        if WORDS.search(ALLOWED.sub("", line)):
            hits.append((n, line.strip()))
    return hits


def tracked_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "*.py", "*.md", "*.toml"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout  # fmt: skip
    return [ROOT / p for p in out.splitlines() if (ROOT / p).is_file()]


def test_the_rule_finds_history_and_allows_fixture_scopes() -> None:
    line = f"measured in the fifth {SESS}"
    assert history_words(line + "\n") == [(1, line)]
    assert history_words(f"as {ISSUE} 12 asks") and history_words(f"{SESS.title()}s ago")
    assert not history_words(f'@pytest.fixture(scope="{SESS}")\ndef f(): ...')
    assert not history_words(f"the pos{SESS} of the lane; {ISSUE} #7496 upstream")


def test_no_tracked_file_speaks_of_project_history() -> None:
    files = tracked_files()
    assert len(files) > 50
    found = [f"{p.relative_to(ROOT)}:{n}: {line}" for p in files
             for n, line in history_words(p.read_text(encoding="utf-8", errors="replace"))]
    assert not found, "history words in tracked files:\n" + "\n".join(found)
