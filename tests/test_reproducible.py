"""Reproducible runs: a grasps file records every setting, and re-planning from it (or from
a settings TOML) gives the same file byte for byte, timing aside."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import trimesh

from isfgrasp import __version__
from isfgrasp.cli import main
from isfgrasp.errors import InputError
from isfgrasp.fitting import FitConfig
from isfgrasp.planner import PlanConfig
from isfgrasp.settings import config_from_dict, config_to_dict, dumps_toml, load_config


def without_timing(path: Path) -> str:
    doc = json.loads(path.read_text())
    doc.pop("timing")
    return json.dumps(doc, indent=1)


@pytest.fixture
def part(tmp_path: Path) -> Path:
    p = tmp_path / "capsule.stl"
    trimesh.creation.capsule(height=0.03, radius=0.009, count=[16, 16]).export(p)
    return p


def test_replan_from_the_grasps_file_is_byte_identical(tmp_path: Path, part: Path) -> None:
    first, again = tmp_path / "first.json", tmp_path / "again.json"
    assert main(["plan", str(part), "--gripper", "groove-r10", "--samples", "6", "--seed", "3",
                 "--friction", "0.4", "--rank-by", "hold", "--include-colliding",
                 "-o", str(first)]) == 0
    doc = json.loads(first.read_text())
    assert doc["isfgrasp_version"] == __version__
    plan = doc["settings"]["plan"]
    # every PlanConfig and FitConfig field is recorded, with the values used
    assert set(plan) == {f.name for f in dataclasses.fields(PlanConfig)}
    assert set(plan["fit"]) == {f.name for f in dataclasses.fields(FitConfig)}
    assert (plan["samples"], plan["seed"], plan["friction"], plan["rank_by"]) == (6, 3, 0.4,
                                                                                 "hold")
    assert doc["settings"]["output"]["include_colliding"] is True
    assert main(["plan", "--replan", str(first), "-o", str(again)]) == 0
    assert first.read_text() != again.read_text()  # the timing differs ...
    assert without_timing(first) == without_timing(again)  # ... and nothing else
    # the same settings through --config of the grasps file, object and gripper given
    third = tmp_path / "third.json"
    assert main(["plan", str(part), "--gripper", "groove-r10", "--config", str(first),
                 "--include-colliding", "-o", str(third)]) == 0
    assert without_timing(first) == without_timing(third)


def test_settings_toml_round_trip_and_override(tmp_path: Path, part: Path) -> None:
    cfg = PlanConfig(samples=5, seed=2, viewpoint=(0.0, 0.0, 0.5), finger_spacing=None,
                     object_mass=0.1, fit=FitConfig(alpha=0.02, levels=3))
    p = tmp_path / "s.toml"
    p.write_text(dumps_toml(cfg))
    assert load_config(p) == cfg
    assert config_from_dict(config_to_dict(cfg)) == cfg
    # the file's settings are used, options given on the command line win
    out = tmp_path / "g.json"
    assert main(["plan", str(part), "--gripper", "groove-r10", "--config", str(p),
                 "--seed", "4", "-o", str(out)]) == 0
    plan = json.loads(out.read_text())["settings"]["plan"]
    assert plan["samples"] == 5 and plan["seed"] == 4 and plan["fit"]["levels"] == 3
    assert plan["finger_spacing"] is None and plan["viewpoint"] == [0.0, 0.0, 0.5]


@pytest.mark.parametrize(("text", "field"), [
    ("sampels = 3", "sampels"), ("[fit]\nlevles = 2", "fit.levles"),
    ("samples = 'many'", "PlanConfig.samples"), ("[fit]\nalpha = nan", "FitConfig.alpha"),
    ("fit = 3", "fit"),
])
def test_settings_file_errors_name_the_key(tmp_path: Path, text: str, field: str) -> None:
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        load_config(p)
    assert e.value.field == field and e.value.path == str(p)


def test_replan_refuses_a_cell_plan_instead_of_dropping_its_table(
        tmp_path: Path, part: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # planned as one part, a plan on a table would lose the table: --replan says so
    on_table, plain, out = tmp_path / "table.json", tmp_path / "plain.json", tmp_path / "o.json"
    lying = tmp_path / "lying.stl"
    mesh = trimesh.load(part)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(1.5708, [0, 1, 0]))
    mesh.apply_translation([0, 0, -mesh.bounds[0, 2]])
    mesh.export(lying)
    assert main(["plan", str(lying), "--gripper", "groove-r10", "--table", "0", "0", "1", "0",
                 "--samples", "4", "-o", str(on_table)]) == 0
    assert json.loads(on_table.read_text())["scene"]["table"] is not None
    assert main(["plan", str(part), "--gripper", "groove-r10", "--samples", "4",
                 "-o", str(plain)]) == 0
    capsys.readouterr()
    for argv, field in ((["--replan", str(on_table)], "scene"),
                        (["--replan", str(plain), "--table", "0", "0", "1", "0"], "--replan")):
        assert main(["plan", *argv, "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f": {field}: " in err[0] and "cell options" in err[0], err
        assert not out.exists()
