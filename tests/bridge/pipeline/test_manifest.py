from pathlib import Path

from bridge.pipeline.manifest import hash_path, is_fresh, read_manifest, write_manifest


def _stage(tmp: Path, name: str, inputs: list[Path], config: dict, calls: list[str]) -> Path:
    """A tiny stage: concatenates its inputs plus the config into out.txt, unless fresh."""
    d = tmp / name
    if is_fresh(d, name, inputs=inputs, config=config):
        return d
    calls.append(name)
    d.mkdir(exist_ok=True)
    text = "".join(p.read_text() for p in inputs) + repr(sorted(config.items()))
    (d / "out.txt").write_text(text)
    write_manifest(d, name, inputs=inputs, config=config)
    return d


def _pipeline(tmp: Path, src: Path, cfg_a: dict, cfg_b: dict, calls: list[str]) -> None:
    a = _stage(tmp, "a", [src], cfg_a, calls)
    _stage(tmp, "b", [a / "out.txt"], cfg_b, calls)


def test_rerun_skips_and_changed_input_reruns_dependents(tmp_path: Path):
    src = tmp_path / "src.txt"
    src.write_text("hello")
    calls: list[str] = []
    _pipeline(tmp_path, src, {"k": 1}, {"m": (1, 2)}, calls)
    assert calls == ["a", "b"]
    calls.clear()
    _pipeline(tmp_path, src, {"k": 1}, {"m": [1, 2]}, calls)  # tuple == list after JSON
    assert calls == []
    _pipeline(tmp_path, src, {"k": 1}, {"m": [1, 3]}, calls)  # only b's config changed
    assert calls == ["b"]
    calls.clear()
    src.write_text("changed")  # input of a changed: a and b rerun
    _pipeline(tmp_path, src, {"k": 1}, {"m": [1, 3]}, calls)
    assert calls == ["a", "b"]
    calls.clear()
    (tmp_path / "b" / "out.txt").write_text("tampered")  # an output changed: b reruns
    _pipeline(tmp_path, src, {"k": 1}, {"m": [1, 3]}, calls)
    assert calls == ["b"]


def test_identical_recomputed_output_does_not_rerun_dependents(tmp_path: Path):
    src = tmp_path / "src.txt"
    src.write_text("x")
    calls: list[str] = []
    _pipeline(tmp_path, src, {"k": 1}, {}, calls)
    calls.clear()
    (tmp_path / "a" / "manifest.json").unlink()  # a reruns, writes identical bytes
    _pipeline(tmp_path, src, {"k": 1}, {}, calls)
    assert calls == ["a"]


def test_hash_path_folder_and_manifest_contents(tmp_path: Path):
    d = tmp_path / "d"
    (d / "sub").mkdir(parents=True)
    (d / "sub" / "x.csv").write_text("1")
    (d / "y.csv").write_text("2")
    h1 = hash_path(d)
    (d / ".hidden").write_text("ignored")
    assert hash_path(d) == h1
    (d / "sub" / "x.csv").write_text("3")
    assert hash_path(d) != h1
    m = write_manifest(d, "s", inputs=[d / "y.csv"], config={"a": 1})
    assert set(m.outputs) == {"sub", "y.csv"}
    back = read_manifest(d)
    assert back is not None and back.inputs == m.inputs and back.versions["python"]
    assert "sumo" in back.versions and "qlk-sumo" in back.versions
    assert read_manifest(tmp_path) is None
    assert not is_fresh(d, "other", inputs=[d / "y.csv"], config={"a": 1})
    assert not is_fresh(d, "s", inputs=[tmp_path / "absent"], config={"a": 1})


def test_inputs_inside_root_are_keyed_relative_so_run_folders_can_move(tmp_path: Path):
    import shutil

    run = tmp_path / "run"
    (run / "stages" / "a").mkdir(parents=True)
    (run / "stages" / "a" / "x.csv").write_text("1")
    b = run / "stages" / "b"
    b.mkdir()
    (b / "out.csv").write_text("2")
    m = write_manifest(b, "b", inputs=[run / "stages" / "a"], config={}, root=run)
    assert list(m.inputs) == ["stages/a"]
    moved = tmp_path / "moved"
    shutil.move(run, moved)
    assert is_fresh(moved / "stages" / "b", "b", inputs=[moved / "stages" / "a"], config={},
                    root=moved)
    assert not is_fresh(moved / "stages" / "b", "b", inputs=[moved / "stages" / "a"], config={})


def test_inputs_in_the_source_tree_are_keyed_so_a_clone_elsewhere_keeps_its_stages(
    tmp_path: Path, monkeypatch
):
    import shutil

    from bridge.pipeline import manifest as M

    real = M.SOURCE_ROOT / "sumo_scenarios" / "dr_chn_merging_zs" / "vtypes.add.xml"
    assert M._key(real, None) == "<source>/sumo_scenarios/dr_chn_merging_zs/vtypes.add.xml"
    clone_a = tmp_path / "a"
    (clone_a / "scen").mkdir(parents=True)
    (clone_a / "scen" / "net.xml").write_text("<net/>")
    stage = tmp_path / "results" / "network"
    stage.mkdir(parents=True)
    (stage / "out.txt").write_text("x")
    monkeypatch.setattr(M, "SOURCE_ROOT", clone_a)
    m = write_manifest(stage, "network", inputs=[clone_a / "scen" / "net.xml"], config={})
    assert list(m.inputs) == ["<source>/scen/net.xml"]
    clone_b = tmp_path / "b"
    shutil.copytree(clone_a, clone_b)
    monkeypatch.setattr(M, "SOURCE_ROOT", clone_b)
    assert is_fresh(stage, "network", inputs=[clone_b / "scen" / "net.xml"], config={})
    (clone_b / "scen" / "net.xml").write_text("<net changed='1'/>")
    assert not is_fresh(stage, "network", inputs=[clone_b / "scen" / "net.xml"], config={})
