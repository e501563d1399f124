"""``vsensor spec --engine FILE`` (issue 10): another engine's specification, with sources."""

from __future__ import annotations

import json

import pytest

from vsensor.cli import main
from vsensor.io.engine import load_engine_file
from vsensor.spec import EngineSpec


@pytest.fixture()
def engine_toml(tmp_path):
    p = tmp_path / "four.toml"
    p.write_text('name = "four"\nn_cyl = 4\nbore = 0.084\nstroke = 0.09\nconrod_length = 0.145\n'
                 'compression_ratio = 16.5\nflywheel_inertia = 0.2\n')
    return p


def test_spec_engine_json_is_that_engine(engine_toml, capsys):
    assert main(["spec", "--engine", str(engine_toml), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    spec = EngineSpec.from_dict(rep["spec"])
    assert spec == load_engine_file(engine_toml).spec
    assert spec.n_cyl == 4 and spec.firing_order == (1, 3, 4, 2)
    assert abs(rep["derived"]["displacement_dm3"] - 4 * 3.14159265 / 4 * 0.084**2 * 0.09 * 1e3) < 1e-4
    # given fields name the file, defaulted ones their rule; nothing claims to be the DC13's
    assert str(engine_toml) in rep["sources"]["bore"]
    assert rep["sources"]["auxiliaries"].startswith("defaulted: none")
    assert "firing_order" in rep["defaulted"] and "bore" not in rep["defaulted"]
    assert not any("DC13" in v for v in rep["sources"].values())


def test_spec_engine_table(engine_toml, capsys):
    assert main(["spec", "--engine", str(engine_toml)]) == 0
    out = capsys.readouterr().out
    assert "Engine specification: four" in out and "defaulted" in out and "throw4" in out


def test_spec_engine_missing_file(tmp_path, capsys):
    assert main(["spec", "--engine", str(tmp_path / "nope.toml")]) == 2
    assert "engine file not found" in capsys.readouterr().err
