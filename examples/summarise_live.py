"""Print the per-driver summary of one or more live experiments' ``live.csv`` tables.

Usage: ``python examples/summarise_live.py LIVE_CSV [LIVE_CSV ...]``, e.g. the tables of three
20-seed copies of ``experiments/live.toml``. The columns are those of
:mod:`bridge.pipeline.live_summary` (the ``summary.csv`` a live experiment writes).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from bridge.pipeline.live_summary import format_summary, summarise_live


def main(argv: list[str]) -> int:
    """Summarise the tables named in ``argv``; 2 on a usage or input error."""
    if not argv:
        print("usage: python examples/summarise_live.py LIVE_CSV [LIVE_CSV ...]", file=sys.stderr)
        return 2
    rows = []
    for name in argv:
        path = Path(name)
        try:
            with path.open(newline="") as fh:
                part = list(csv.DictReader(fh))
            summarise_live(part, source=str(path))  # names the file and line of a bad row
        except OSError as exc:
            print(f"{path}: {exc.strerror}", file=sys.stderr)
            return 2
        except ValueError as exc:
            print(exc, file=sys.stderr)
            return 2
        rows.extend(part)
    sys.stdout.write(format_summary(summarise_live(rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
