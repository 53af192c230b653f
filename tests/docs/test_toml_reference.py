"""``docs/experiment-toml.md`` is generated from the configuration and matches it."""

from __future__ import annotations

import re
from pathlib import Path

from bridge.pipeline.config import ExperimentConfig, parse_config
from bridge.pipeline.live import LiveConfig
from bridge.pipeline.markdown import ROOT, TOML_REFERENCE, toml_reference
from bridge.pipeline.refinement import RefinementConfig

DOC = ROOT / TOML_REFERENCE


def table_rows(text: str) -> list[tuple[str, str, str]]:
    """``(section, key, default)`` of every row of the reference's tables.

    ``section`` is the table's heading (``experiment`` or ``experiment.learner``), ``default``
    the text of the row's default column.
    """
    rows = []
    section = ""
    for line in text.splitlines():
        m = re.match(r"## `\[(experiment(?:\.\w+)?)\]`", line)
        if m:
            section = m.group(1)
        m = re.match(r"\| `(\w+)` \| [^|]* \| (`[^`]*`|[^|`]*) \|", line)
        if m and section:
            rows.append((section, m.group(1), m.group(2).strip("`")))
    return rows


def documented_keys(text: str) -> set[str]:
    """Every ``section.key`` of the reference's tables (``experiment.key`` at the top)."""
    return {f"{section}.{key}" for section, key, _ in table_rows(text)}


def config_keys() -> set[str]:
    """Every key the configuration accepts, read from its defaults (not from the generator)."""
    keys: set[str] = set()
    for name, value in ExperimentConfig().to_dict().items():
        if isinstance(value, dict):
            keys |= {f"experiment.{name}.{k}" for k in value}
        else:
            keys.add(f"experiment.{name}")
    live = LiveConfig()
    keys |= {f"experiment.live.{k}" for k in vars(live) if k not in ("name", "output")}
    study = RefinementConfig()
    keys |= {f"experiment.refinement.{k}" for k in vars(study) if k not in ("name", "output")}
    return keys


def test_the_reference_is_the_generated_text() -> None:
    assert DOC.read_text(encoding="utf-8") == toml_reference(), (
        f"{TOML_REFERENCE} is out of date: run `make docs`")


def test_the_reference_names_every_key_and_no_other() -> None:
    documented = documented_keys(DOC.read_text(encoding="utf-8"))
    known = config_keys()
    assert not known - documented, f"keys missing from the reference: {sorted(known - documented)}"
    assert not documented - known, f"keys that do not exist: {sorted(documented - known)}"


def test_every_documented_key_is_accepted_with_its_documented_default() -> None:
    import tomllib

    standalone = {"live": LiveConfig, "refinement": RefinementConfig}
    checked = 0
    for heading, key, default in table_rows(DOC.read_text(encoding="utf-8")):
        section = heading.removeprefix("experiment").removeprefix(".")
        if section == "" or default == "unset":
            continue
        value = tomllib.loads(f"v = {default}")["v"]
        data = {"experiment": {section: {key: value}}}
        if section in standalone:
            cls = standalone[section]
            got = cls.from_toml(data, "<doc>").to_dict()[key]
            assert got == cls().to_dict()[key], (section, key)
        else:
            got = getattr(parse_config(data), section).to_dict()[key]
            assert got == getattr(ExperimentConfig(), section).to_dict()[key], (section, key)
        checked += 1
    assert checked > 40


def test_a_changed_definition_fails_the_check(tmp_path: Path) -> None:
    broken = toml_reference().replace("| `max_iter` |", "| `max_iterations` |")
    assert broken != DOC.read_text(encoding="utf-8")
    documented = documented_keys(broken)
    assert "experiment.learner.max_iterations" in documented - config_keys()
    assert "experiment.learner.max_iter" in config_keys() - documented
