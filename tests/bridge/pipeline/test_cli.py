from pathlib import Path

import pytest

from bridge.cli.main import main
from bridge.pipeline.demo import demo_config

ROOT = Path(__file__).resolve().parents[3]


def test_demo_never_writes_into_results_paper(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    with pytest.raises(ValueError, match="never writes into"):
        demo_config("results/paper")
    with pytest.raises(ValueError, match="never writes into"):
        demo_config(str(ROOT / "results" / "paper" / "sub"))
    assert main(["demo", "--out", "results/paper"]) == 1
    assert "never writes into" in capsys.readouterr().err
    cfg = demo_config()
    assert cfg.output == "results/demo" and cfg.departures


def test_run_rejects_unknown_stage_and_bad_config(tmp_path: Path, capsys):
    good = tmp_path / "e.toml"
    good.write_text(f'[experiment]\nname = "e"\noutput = "{tmp_path / "out"}"\n')
    assert main(["run", str(good), "--stage", "bogus"]) == 1
    assert "--stage: expected one of network, recording" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[experiment.batch]\nworkers = 0\n")
    assert main(["batch", str(bad)]) == 1
    assert "experiment.batch.workers: expected a value > 0, got 0" in (
        capsys.readouterr().err)
    assert main(["run", str(tmp_path / "absent.toml")]) == 1


def test_run_network_stage_writes_manifest_and_skips_on_rerun(tmp_path: Path, capsys):
    out = tmp_path / "out"
    toml = tmp_path / "e.toml"
    toml.write_text(f'[experiment]\nname = "e"\noutput = "{out}"\n')
    assert main(["run", str(toml), "--stage", "network", "--quiet"]) == 0
    assert (out / "stages" / "network" / "manifest.json").exists()
    assert (out / "experiment.json").exists()
    capsys.readouterr()
    assert main(["run", str(toml), "--stage", "network", "--quiet"]) == 0
    assert "stage network: up to date, skipped" in capsys.readouterr().out
