from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bridge.data.demos import (
    INTERACTION_COLUMNS,
    TRAJECTORY_COLUMNS,
    load_demonstrations,
    load_interactions,
    load_merge_config,
    write_extraction,
)
from bridge.data.extract import extract_interactions, pairing_for_grid
from bridge.data.tracks import read_tracks
from qlk.games.merge import make_merge_game
from tests.bridge.data import synthetic as syn


@pytest.fixture(scope="module")
def extracted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list, object]:
    d = tmp_path_factory.mktemp("demos")
    rows = syn.merge_ahead_rows()
    # the second scene 1000 s later in the same file: ids 11, 12 (merge-behind)
    late = [r.split(",") for r in syn.merge_behind_rows()]
    for r in late:
        r[1] = str(int(r[1]) + 10000)
        r[2] = str(int(r[2]) + 1000000)
    rows += [",".join(r) for r in late]
    tracks, _ = read_tracks(syn.write(d / "tracks.csv", rows))
    mg = make_merge_game()
    inters, report = extract_interactions(
        tracks,
        syn.straight_zone(),
        merge_game=mg,
        rng=np.random.default_rng(0),
        n_train=1,
        n_test=1,
    )
    out = d / "out"
    write_extraction(
        inters,
        report,
        out,
        grid=mg.grid,
        pairing=pairing_for_grid(mg.config),
        provenance={"test": True},
    )
    return out, inters, mg


def test_files_and_columns(extracted) -> None:  # type: ignore[no-untyped-def]
    out, inters, _ = extracted
    i = pd.read_csv(out / "interactions.csv")
    t = pd.read_csv(out / "trajectories.csv")
    assert list(i.columns) == list(INTERACTION_COLUMNS)
    assert list(t.columns) == list(TRAJECTORY_COLUMNS)
    assert sorted(i["split"]) == ["test", "train"]
    assert set(i["car1_decision"]) == {"merge-ahead", "merge-behind"}
    assert set(i["car2_decision"]) == {"yield", "not-yield"}
    assert len(t) == 2 * sum(len(x.trajectory) for x in inters)
    assert t.groupby("interaction_id")["action"].apply(lambda a: a.isna().sum()).tolist() == [2, 2]
    meta = json.loads((out / "extract.json").read_text())
    assert meta["game"] == "merge" and meta["provenance"] == {"test": True}
    assert meta["report"]["interactions"] == 2


def test_round_trip(extracted) -> None:  # type: ignore[no-untyped-def]
    out, inters, mg = extracted
    assert load_merge_config(out) == mg.config
    train = load_demonstrations(out, split="train", game=mg.game)
    test = load_demonstrations(out, split="test", game=mg.game)
    assert len(train) == len(test) == 1
    by_split = {i.split: i for i in inters}
    np.testing.assert_array_equal(train[0].states, by_split["train"].demonstration.states)
    np.testing.assert_array_equal(test[0].actions, by_split["test"].demonstration.actions)
    loaded = load_interactions(out, split=None)
    assert [x.interaction_id for x in loaded] == [0, 1]
    tr = loaded[0].trajectory
    assert set(tr["car"]) == {1, 2} and (tr["lane"].isin(["ending", "target", "other"])).all()
    assert loaded[0].info["car1_role"] == "merger"


def test_loader_bad_input(extracted, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out, _, _ = extracted
    with pytest.raises(ValueError, match="split: expected one of"):
        load_demonstrations(out, split="validation")
    with pytest.raises(FileNotFoundError, match="no interactions.csv"):
        load_demonstrations(tmp_path)
    bad = tmp_path / "bad"
    bad.mkdir()
    i = pd.read_csv(out / "interactions.csv")
    i.to_csv(bad / "interactions.csv", index=False)
    t = pd.read_csv(out / "trajectories.csv")
    t.drop(columns=["state"]).to_csv(bad / "trajectories.csv", index=False)
    with pytest.raises(ValueError, match=r"trajectories.csv: line 1: missing column\(s\) state"):
        load_demonstrations(bad)
    t2 = t.copy()
    t2.loc[(t2["interaction_id"] == 0) & (t2["step"] == 3) & (t2["car"] == 1), "state"] += 1
    t2.to_csv(bad / "trajectories.csv", index=False)
    with pytest.raises(ValueError, match="cars disagree on state"):
        load_demonstrations(bad, split=None)
    t3 = t.copy()
    t3.loc[t3["step"] == 3, "state"] += 1
    t3.to_csv(bad / "trajectories.csv", index=False)
    with pytest.raises(ValueError, match=r"demonstration 'interaction-\d': step 2"):
        load_demonstrations(bad, split=None, game=extracted[2].game)
    i2 = i.copy()
    i2.loc[0, "split"] = "dev"
    i2.to_csv(bad / "interactions.csv", index=False)
    with pytest.raises(ValueError, match="interactions.csv: line 2: split"):
        load_demonstrations(bad)
    (bad / "extract.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_merge_config(bad)
    (bad / "extract.json").write_text(json.dumps({"schema_version": 99}))
    with pytest.raises(ValueError, match="schema_version: expected 1, got 99"):
        load_merge_config(bad)
    (bad / "extract.json").write_text(
        json.dumps({"schema_version": 1, "merge_config": {"n_x1": 1}})
    )
    with pytest.raises(ValueError, match="n_x1"):
        load_merge_config(bad)
