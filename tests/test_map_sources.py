"""The map sets of a run (hmasar_ti.maps): split_source, resolve_eval_maps and resolve_training_maps,
relative paths by hmasar_ti.config.resolve_path, and when a fall-back stands in for an absent file."""
from pathlib import Path

import pytest
from conftest import make_cfg

import hmasar_ti.config as config
from hmasar_ti import load_maps, save_maps
from hmasar_ti.maps import (MapError, resolve_eval_maps, resolve_training_maps, shipped_eval_maps,
                            split_source)


@pytest.fixture
def elsewhere(tmp_path, monkeypatch):
    """A repo root that holds nothing (so that ../shared is absent from it), the working directory tmp_path."""
    root = tmp_path / "elsewhere"
    root.mkdir()
    monkeypatch.setattr(config, "REPO_ROOT", root)
    monkeypatch.chdir(tmp_path)
    return root


def test_split_source_takes_the_slice_off_an_npz_and_nothing_else(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert split_source("no/such/file.npz:0:10") == (Path("no/such/file.npz"), ":0:10")
    assert split_source("no/such/file.NPZ:-5:") == (Path("no/such/file.NPZ"), ":-5:")
    assert split_source("no/such/file.npz") == (Path("no/such/file.npz"), "")
    assert split_source("no/such/map.yaml") == (Path("no/such/map.yaml"), "")
    # a file whose name ends like a slice is that file
    (tmp_path / "odd.npz:1:2").write_bytes(b"")
    assert split_source("odd.npz:1:2") == (Path("odd.npz:1:2"), "")


def test_a_user_named_eval_source_that_is_absent_is_an_error_naming_it():
    notices = []
    cfg = make_cfg("eval.maps=no/such/file.npz:0:10", "eval.fallback_maps=generated:4:9")
    with pytest.raises(MapError, match=r"eval.maps = 'no/such/file.npz:0:10': map file .*no/such/file.npz "
                                       r"does not exist \(eval.fallback_maps only stands in for the shipped default"):
        resolve_eval_maps(cfg, notice=notices.append)
    assert not notices


def test_the_shipped_eval_default_falls_back_with_a_notice(elsewhere):
    notices = []
    assert make_cfg().eval.maps == shipped_eval_maps()
    got = resolve_eval_maps(make_cfg("eval.fallback_maps=generated:4:9"), notice=notices.append)
    assert len(got) == 4 and got.source == "generated:4:9"
    assert "absent" in notices[0] and "generated:4:9" in notices[0]
    with pytest.raises(MapError, match=r"does not exist \(and eval.fallback_maps is empty\)"):
        resolve_eval_maps(make_cfg("eval.fallback_maps="))
    # a fall-back file follows the same path rule (here: from the repo root)
    save_maps(elsewhere / "four.npz", load_maps("generated:4:3"))
    got = resolve_eval_maps(make_cfg("eval.fallback_maps=four.npz:1:4"), notice=notices.append)
    assert len(got) == 3 and got.source == f"{elsewhere / 'four.npz'}:1:4"


def test_a_relative_eval_path_is_taken_from_the_working_directory_then_the_repo_root(tmp_path, elsewhere,
                                                                                    monkeypatch):
    notices = []
    save_maps(elsewhere / "three.npz", load_maps("generated:3:2"))
    got = resolve_eval_maps(make_cfg("eval.maps=three.npz:1:3"), notice=notices.append)
    assert len(got) == 2 and got.source == f"{elsewhere / 'three.npz'}:1:3" and not notices
    # where the working directory holds the file too, that one is taken
    save_maps(tmp_path / "three.npz", load_maps("generated:5:2"))
    got = resolve_eval_maps(make_cfg("eval.maps=three.npz:1:5"), notice=notices.append)
    assert len(got) == 4 and got.source == "three.npz:1:5" and not notices


def test_training_maps_fall_back_with_a_notice_or_fail_naming_the_source(elsewhere, capsys):
    cfg = make_cfg("maps.source=../no/such/maps.npz:0:10", "train.fallback_maps=generated:3:0")
    maps = resolve_training_maps(cfg)
    err = capsys.readouterr().err
    assert len(maps) == 3 and "notice: maps.source '../no/such/maps.npz:0:10' is absent" in err
    assert "train.fallback_maps 'generated:3:0'" in err
    notices = []
    assert len(resolve_training_maps(cfg, notice=notices.append)) == 3 and len(notices) == 1
    with pytest.raises(MapError, match=r"map source '../no/such/maps.npz' does not exist"):
        resolve_training_maps(make_cfg("maps.source=../no/such/maps.npz", "train.fallback_maps="))
    with pytest.raises(MapError, match=r"map file '../no/such/maps.npz' does not exist"):
        resolve_training_maps(make_cfg("maps.source=../no/such/maps.npz:0:2", "train.fallback_maps="))


def test_a_relative_training_path_is_taken_from_the_working_directory_then_the_repo_root(tmp_path, elsewhere):
    save_maps(elsewhere / "six.npz", load_maps("generated:6:1"))
    got = resolve_training_maps(make_cfg("maps.source=six.npz:2:5"))
    assert len(got) == 3 and got.source == f"{elsewhere / 'six.npz'}:2:5"
    save_maps(tmp_path / "six.npz", load_maps("generated:4:1"))
    assert len(resolve_training_maps(make_cfg("maps.source=six.npz"))) == 4
    # the fall-back follows the same rule
    got = resolve_training_maps(make_cfg("maps.source=absent.npz", "train.fallback_maps=six.npz:1:4"),
                                notice=lambda message: None)
    assert len(got) == 3 and got.source == "six.npz:1:4"
