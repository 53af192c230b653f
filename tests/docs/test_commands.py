"""Every code block of the documentation runs here, or is marked as needing what tests lack.

A fenced block in README.md, results/README.md or docs/*.md is one of:

* ``sh``: run with bash (``set -euo pipefail``) in a scratch folder that links every entry of
  the repository (so ``experiments/``, ``sumo_scenarios/``, ``results/`` and ``.venv/`` are
  there and outputs land in the scratch folder), ``.venv/bin`` first on ``PATH``;
* ``python``: run as a script in the same kind of folder;
* ``toml``: an experiment file, read by the configuration as ``qlk-sumo run`` reads it;
* ``mermaid``: a diagram;
* preceded by ``<!-- example: PATH -->``: the file PATH, as written, which a test under
  ``tests/`` runs;
* preceded by ``<!-- output: WHAT -->``: what a command prints (not a command);
* preceded by ``<!-- no-test: REASON -->``: needs something the tests cannot have (the GUI,
  the licensed dataset, minutes of CPU); its ``qlk-sumo`` commands are still checked against
  the command line's own options, as are the inline ``qlk-sumo ...`` commands of the prose.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.docs.conftest import ROOT, doc_files

FENCE = re.compile(r"^```(\w*)\n(.*?)^```\n", re.S | re.M)
MARKER = re.compile(r"<!-- (no-test|example|output): (.+?) -->\s*$")
RUNNABLE = {"sh", "python", "toml"}


@dataclass(frozen=True)
class Block:
    path: Path
    line: int
    lang: str
    code: str
    marker: str  # "", "no-test", "example" or "output"
    note: str

    @property
    def id(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def blocks(path: Path) -> list[Block]:
    text = path.read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        mk = MARKER.match(before.strip())
        out.append(Block(path, text.count("\n", 0, m.start()) + 1, m.group(1), m.group(2),
                         mk.group(1) if mk else "", mk.group(2).strip() if mk else ""))
    return out


ALL = [b for p in doc_files() for b in blocks(p)]


def scratch(tmp_path: Path) -> Path:
    """A folder that links every top-level entry of the repository except its .git."""
    work = tmp_path / "work"
    work.mkdir()
    for entry in ROOT.iterdir():
        if entry.name not in (".git", "tmp", "build"):
            (work / entry.name).symlink_to(entry)
    return work


def run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PATH=f"{ROOT / '.venv' / 'bin'}{os.pathsep}{os.environ['PATH']}",
               MPLBACKEND="Agg")  # fmt: skip
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


# ----------------------------------------------------------------- the command line's options
def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def check_command(words: list[str]) -> list[str]:
    """Problems of one ``qlk-sumo ...`` command line: an unknown command or option."""
    from bridge.cli.main import build_parser

    parser = build_parser()
    problems = []
    rest = words[1:]
    while rest and not rest[0].startswith("-"):
        subs = _subparsers(parser)
        if not subs:
            break
        if rest[0] not in subs:
            if rest[0].isupper() or rest[0] in ("COMMAND", "..."):  # a placeholder
                return problems
            problems.append(f"unknown command {rest[0]!r} in {' '.join(words)}")
            return problems
        parser = subs[rest[0]]
        rest = rest[1:]
    options = {s for a in parser._actions for s in a.option_strings}
    for w in rest:
        opt = w.split("=", 1)[0]
        if opt.startswith("--") and opt not in options:
            problems.append(f"unknown option {opt} of {' '.join(words[:3])}")
    return problems


def commands_in(code: str) -> list[list[str]]:
    out = []
    for line in code.replace("\\\n", " ").splitlines():
        line = line.split(" #", 1)[0].strip()
        for part in re.split(r"&&|\|\||;|\|", line):
            try:
                words = shlex.split(part)
            except ValueError:
                words = part.split()
            words = [w for w in words if "=" not in w or w.startswith("-")] if words else []
            if words and Path(words[0]).name == "qlk-sumo":
                out.append(words)
    return out


def inline_commands(text: str) -> list[list[str]]:
    spans = re.findall(r"`((?:\.venv/bin/)?qlk-sumo [^`]+)`", text)
    return [s.split() for s in spans]


def test_every_block_is_run_or_marked() -> None:
    loose = [b.id for b in ALL if not b.marker and b.lang not in RUNNABLE | {"mermaid"}]
    assert not loose, f"code blocks without a language this test runs, or a marker: {loose}"
    assert all(b.note for b in ALL if b.marker), "a marker needs its reason, path or command"
    assert len([b for b in ALL if not b.marker and b.lang in RUNNABLE]) >= 6


def test_every_qlk_sumo_command_shown_exists_with_its_options() -> None:
    problems = []
    for path in doc_files():
        text = path.read_text(encoding="utf-8")
        shown = [w for b in blocks(path) if b.marker != "output" for w in commands_in(b.code)]
        for words in inline_commands(text) + shown:
            problems += [f"{path.relative_to(ROOT)}: {p}" for p in check_command(words)]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("block", [b for b in ALL if b.marker == "example"], ids=lambda b: b.id)
def test_an_example_block_is_its_file_and_a_test_runs_it(block: Block) -> None:
    assert block.code == (ROOT / block.note).read_text(encoding="utf-8")
    runners = [p for p in (ROOT / "tests").rglob("*.py")
               if p.parent.name != "docs" and block.note in p.read_text(encoding="utf-8")]
    assert runners, f"no test runs {block.note}"


@pytest.mark.parametrize("block", [b for b in ALL if not b.marker and b.lang == "sh"],
                         ids=lambda b: b.id)
def test_a_shell_block_runs(block: Block, tmp_path: Path) -> None:
    work = scratch(tmp_path)
    proc = run(["bash", "-c", "set -euo pipefail\n" + block.code], work)
    assert proc.returncode == 0, (
        f"{block.id}:\n{block.code}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}")


@pytest.mark.parametrize("block", [b for b in ALL if not b.marker and b.lang == "python"],
                         ids=lambda b: b.id)
def test_a_python_block_runs(block: Block, tmp_path: Path) -> None:
    work = scratch(tmp_path)
    (work / "block.py").write_text(block.code, encoding="utf-8")
    proc = run([sys.executable, "block.py"], work)
    assert proc.returncode == 0, f"{block.id}:\n{proc.stderr[-3000:]}"


@pytest.mark.parametrize("block", [b for b in ALL if not b.marker and b.lang == "toml"],
                         ids=lambda b: b.id)
def test_a_toml_block_is_a_valid_experiment(block: Block, tmp_path: Path) -> None:
    from bridge.pipeline.config import load_config
    from bridge.pipeline.live import LiveConfig

    path = tmp_path / "experiment.toml"
    path.write_text(block.code, encoding="utf-8")
    data = tomllib.loads(block.code)
    if "live" in data.get("experiment", {}):
        LiveConfig.from_toml(data, str(path))
    else:
        load_config(path)


def test_the_checks_catch_a_broken_block(tmp_path: Path) -> None:
    assert check_command(["qlk-sumo", "simulate", "--model", "M", "--no-such-option"])
    assert check_command(["qlk-sumo", "simulat", "--model", "M"])
    assert not check_command(["qlk-sumo", "net", "merges", "--net", "NET", "--json"])
    page = tmp_path / "page.md"
    page.write_text("text\n\n```text\nfree text\n```\n\n<!-- no-test: needs sumo-gui -->\n"
                    "```sh\nqlk-sumo simulate --gui\n```\n")  # fmt: skip
    found = blocks(page)
    assert [(b.lang, b.marker) for b in found] == [("text", ""), ("sh", "no-test")]
    assert commands_in(found[1].code) == [["qlk-sumo", "simulate", "--gui"]]
