"""The known-driver recording of the pipeline (``bridge.pipeline.known``)."""

from __future__ import annotations

import json

from bridge.pipeline.config import DriversConfig
from bridge.pipeline.known import record_known

GRID = dict(n_x1=25, n_x2=25, n_v1=3, n_v2=3, accelerations=[-12.0, 0.0, 12.0])


def test_a_recording_names_no_folder_of_its_own(tmp_path):
    """Two recordings in two folders (the stage's scratch folders) write the same metadata."""
    drivers = DriversConfig(weights=((10.0, -5.0, 30.0), (5.0, -10.0, 30.0)),
                            level_pairs=((1, 1),), seeds=(21,), duration=20.0, warmup=10.0)
    texts = []
    for name in ("a", "b"):
        out = tmp_path / name
        out.mkdir()
        tracks = record_known(out, scenario="dr_chn_merging_zs", grid=GRID, drivers=drivers,
                              log=lambda *_: None)  # fmt: skip
        meta = tracks / "L1-1_s21" / "recording.json"
        texts.append(meta.read_text())
        info = json.loads(texts[-1])
        assert "--out tracks/L1-1_s21" in info["command"]
        assert info["drivers"]["model"] == "true.json"
        assert str(tmp_path) not in texts[-1]
    assert texts[0] == texts[1]
