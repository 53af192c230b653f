from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def readme_example(path: str) -> str:
    """The code block of the README that follows ``<!-- example: PATH -->``."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(rf"<!-- example: {re.escape(path)} -->\n```python\n(.*?)```", text, re.S)
    assert m, f"README.md has no example block for {path}"
    return m.group(1)


def test_the_readme_traci_example_runs_as_written(tmp_path: Path) -> None:
    code = readme_example("examples/learned_drivers_traci.py")
    assert code == (ROOT / "examples" / "learned_drivers_traci.py").read_text(encoding="utf-8")
    lines = [ln for ln in code.splitlines() if ln.strip() and not ln.startswith('"""')]
    assert len(lines) <= 16
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(script), str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    m = re.search(r"^(\d+) merge pairs driven by the learned model -> (.+)$", proc.stdout, re.M)
    assert m and m.group(2) == str(out)
    n = int(m.group(1))
    assert n >= 1
    rows = (out / "interactions.csv").read_text().splitlines()
    assert len(rows) == n + 1 and rows[0].startswith("run_id,interaction_id,algorithm")
    assert all(",qlk,live," in r for r in rows[1:])
    steps = (out / "steps.csv").read_text().splitlines()
    assert len(steps) > 2 * n and ",merger,1," in steps[1] + steps[2]
    assert '"source": "LearnedDrivers"' in (out / "run.json").read_text()
