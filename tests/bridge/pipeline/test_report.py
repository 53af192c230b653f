from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bridge.cli.main import main
from bridge.pipeline.report import aggregate_table1, final_weights, format_table1, write_report

PNG = b"\x89PNG\r\n\x1a\n"


def _history() -> pd.DataFrame:
    rows = []
    for alg in ("lf", "qlk"):
        for restart in range(2):
            for it in range(4):
                rows.append({"algorithm": alg, "restart": restart, "iteration": it,
                             "objective": -10.0 + it, "loglik": -12.0 + it + restart,
                             "w:car1:progress": 0.1 * it + restart, "w:car1:comfort": -0.2 * it,
                             "w:car2:progress": 0.3 * it, "w:car2:safety": 1.0 - it})
    return pd.DataFrame(rows)


def _run_dir(tmp: Path) -> Path:
    run = tmp / "run"
    (run / "stages" / "learn").mkdir(parents=True)
    (run / "stages" / "analyse").mkdir(parents=True)
    _history().to_csv(run / "stages" / "learn" / "history.csv", index=False)
    pd.DataFrame({
        "algorithm": ["qlk", "qlk", "lf", "lf"], "seed": [0, 1, 0, 1],
        "traj_score": [1.0, 3.0, 4.0, 4.0], "deci_score": [0.8, 0.9, 0.5, 0.7],
    }).to_csv(run / "stages" / "analyse" / "table1_runs.csv", index=False)
    t = np.arange(0, 3, 0.5)
    ex = []
    for src, off in (("recorded", 0.0), ("qlk", 0.3), ("lf", 1.0)):
        for role, y in (("merger", 0.0), ("target", 4.0)):
            for tt in t:
                ex.append({"source": src, "role": role, "time": tt, "x": -20 + 8 * tt + off,
                           "y": y + (off if role == "merger" else 0)})
    pd.DataFrame(ex).to_csv(run / "stages" / "analyse" / "example.csv", index=False)
    return run


def test_table1_aggregation_and_format():
    runs = pd.DataFrame({"algorithm": ["lf", "qlk", "qlk"], "seed": [0, 0, 1],
                         "traj_score": [4.0, 1.0, 3.0], "deci_score": [0.5, 0.8, 1.0]})
    t = aggregate_table1(runs)
    assert list(t["algorithm"]) == ["qlk", "lf"]  # paper order
    q = t.iloc[0]
    assert q["n_runs"] == 2 and q["traj_score"] == 2.0
    assert q["deci_score"] == pytest.approx(0.9)
    assert q["traj_score_sd"] == pytest.approx(np.sqrt(2.0))
    assert t.iloc[1]["traj_score_sd"] == 0.0
    assert "seed" not in t.columns
    text = format_table1(t)
    assert "Ours (ql-k)" in text and "2.00 +- 1.41" in text and "LF-MaxEnt IRL" in text
    with pytest.raises(ValueError, match="deci_score"):
        aggregate_table1(runs.drop(columns="deci_score"))


def test_final_weights_long_form():
    w = final_weights(_history())
    assert len(w) == 2 * 2 * 4
    q0 = w[(w["algorithm"] == "qlk") & (w["restart"] == 1)]
    assert set(q0["iteration"]) == {3}
    assert q0[q0["feature"] == "progress"].set_index("car")["weight"].to_dict() == pytest.approx(
        {"car1": 1.3, "car2": 0.9})


def test_write_report_and_cli_regenerate(tmp_path: Path, capsys):
    run = _run_dir(tmp_path)
    res = write_report(run)
    assert res.skipped == ()
    names = {p.relative_to(run).as_posix() for p in res.files}
    assert {"history.csv", "weights.csv", "table1.csv", "table1_runs.csv",
            "figures/loglik_history.png", "figures/weights_qlk.png", "figures/weights_lf.png",
            "figures/scores.png", "figures/example_interaction.png"} <= names
    for p in res.files:
        if p.suffix == ".png":
            assert p.read_bytes().startswith(PNG) and p.stat().st_size > 5000
    t1 = pd.read_csv(run / "table1.csv")
    assert t1.set_index("algorithm")["traj_score"].to_dict() == {"qlk": 2.0, "lf": 4.0}
    before = (run / "table1.csv").read_bytes()
    (run / "table1.csv").unlink()
    (run / "figures" / "scores.png").unlink()
    assert main(["report", str(run)]) == 0
    assert (run / "table1.csv").read_bytes() == before
    assert (run / "figures" / "scores.png").exists()
    out = capsys.readouterr().out
    assert "Ours (ql-k)" in out and "Traj. Score" in out


def test_report_of_a_non_run_folder_is_an_error(tmp_path: Path, capsys):
    assert main(["report", str(tmp_path)]) == 1
    assert "not a run folder" in capsys.readouterr().err


def test_partial_run_skips_with_notes(tmp_path: Path):
    run = tmp_path / "r"
    (run / "stages" / "learn").mkdir(parents=True)
    _history().to_csv(run / "stages" / "learn" / "history.csv", index=False)
    res = write_report(run, figures=False)
    assert res.table1 is None
    assert any("Table I" in s for s in res.skipped)
    assert not (run / "figures").exists()
