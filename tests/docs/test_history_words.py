"""The project speaks of what it does, not of how it was made.

No tracked ``*.py``, ``*.md`` or ``*.toml`` file names a working session or an issue number.
The one use of the word allowed is pytest's fixture scope (``scope="session"``, and the
``session`` fixture-scope words of pytest's own API such as ``pytest.Session``).
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
WORDS = re.compile(r"\bsessions?\b|issue [0-9]", re.I)
ALLOWED = re.compile(r"""scope\s*=\s*["']session["']|pytest\.Session\b|\bsession(start|finish)\b""")


def history_words(text: str) -> list[tuple[int, str]]:
    """``(line number, line)`` of every line that names a session or an issue number."""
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
    line = "measured in the fifth session"
    assert history_words(line + "\n") == [(1, line)]
    assert history_words("as issue 12 asks") and history_words("Sessions ago")
    assert not history_words('@pytest.fixture(scope="session")\ndef f(): ...')
    assert not history_words("the possession of the lane; issue #7496 upstream")


def test_no_tracked_file_speaks_of_sessions_or_issue_numbers() -> None:
    files = tracked_files()
    assert len(files) > 50
    found = [f"{p.relative_to(ROOT)}:{n}: {line}" for p in files
             for n, line in history_words(p.read_text(encoding="utf-8", errors="replace"))]
    assert not found, "history words in tracked files:\n" + "\n".join(found)
