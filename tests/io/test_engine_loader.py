"""The one engine loader :func:`vsensor.io.engine.load_engine`: every kind of source a
command accepts gives the same engine, says where each field came from, and a user's
engine file never silently gets DC13 values."""

from __future__ import annotations

import json

import pytest

from vsensor.errors import VsensorError
from vsensor.io.engine import EngineFile, load_engine, load_engine_file, read_mapping
from vsensor.spec import dc13

USER = {"name": "single", "n_cyl": 1, "bore": 0.068, "stroke": 0.054, "conrod_length": 0.085,
        "compression_ratio": 9.0, "total_inertia": 0.08}


def test_json_toml_and_dict_give_the_same_engine(tmp_path):
    j = tmp_path / "e.json"
    j.write_text(json.dumps(USER))
    t = tmp_path / "e.toml"
    t.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in USER.items()) + "\n")
    a, b, c = load_engine(j), load_engine(t), load_engine(dict(USER))
    assert a.spec == b.spec == c.spec
    assert a.source == str(j) and c.source == "dict"
    assert a.preset is None and "friction" in a.defaulted and "auxiliaries" in a.defaulted
    assert a.spec.auxiliaries.fuel_pump_mean_torque == 0.0  # never the DC13 auxiliaries
    assert load_engine_file(j).spec == a.spec


def test_field_sources_name_the_file_a_default_or_the_preset(tmp_path):
    j = tmp_path / "e.json"
    j.write_text(json.dumps(USER))
    src = load_engine(j).field_sources()
    assert src["bore"] == f"the engine file {j}"
    assert src["friction"].startswith("defaulted: generic FMEP")
    pre = load_engine({"preset": "dc13", "bore": 0.14}).field_sources()
    assert pre["stroke"].startswith("defaulted: DC13-class preset")
    assert pre["bore"] == "the engine file dict"


def test_complete_spec_under_engine_key_and_engine_spec(tmp_path):
    full = tmp_path / "cal.json"
    full.write_text(json.dumps({"engine": dc13().to_dict(), "calibration": {}}))
    ef = load_engine(full)
    assert ef.spec == dc13() and ef.defaulted == {}
    assert load_engine(dc13()).spec == dc13() and load_engine(dc13()).source == "EngineSpec"
    assert load_engine(ef) is ef


def test_bench_file_metadata(tmp_path, monkeypatch):
    import vsensor.io.engine as eng

    meta = {"engine": dc13().to_dict(), "engine_defaults": {"friction": "generic"}}
    monkeypatch.setattr(eng, "read_meta", lambda p: meta)
    ef = load_engine(tmp_path / "wp.npz")
    assert isinstance(ef, EngineFile) and ef.spec == dc13()
    assert ef.defaulted == {"friction": "generic"} and ef.source.endswith("wp.npz")
    monkeypatch.setattr(eng, "read_meta", lambda p: {})
    with pytest.raises(VsensorError, match="holds no engine"):
        load_engine(tmp_path / "wp.npz")


def test_errors_name_the_file(tmp_path):
    with pytest.raises(VsensorError, match="engine file not found"):
        load_engine(tmp_path / "none.toml")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(VsensorError, match="bad.json: not a valid JSON"):
        read_mapping(bad)
    part = tmp_path / "part.json"
    part.write_text(json.dumps({"n_cyl": 1}))
    with pytest.raises(VsensorError, match="part.json: the engine file must give bore"):
        load_engine(part)
    with pytest.raises(VsensorError, match="got int"):
        load_engine(3)


# ----------------------------------------------------------------------------- limits (second round)
import codecs  # noqa: E402

import pytest  # noqa: E402

from vsensor.errors import VsensorError as _VE  # noqa: E402
from vsensor.io.engine import MAX_CYLINDERS, load_engine as _load  # noqa: E402

_FOUR = {"n_cyl": 4, "bore": 0.1, "stroke": 0.1, "conrod_length": 0.16, "compression_ratio": 17.0,
         "total_inertia": 0.5}


@pytest.mark.parametrize("change, match", [
    ({"compression_ratio": 1e6}, "compression_ratio"),
    ({"stroke": 1e-9}, "stroke"),
    ({"bore": 10.0, "total_inertia": 1e9}, "bore"),
    ({"n_cyl": 10**7}, "n_cyl"),
    ({"n_cyl": MAX_CYLINDERS + 1}, "n_cyl"),
    ({"firing_order": [1, 2, 3, 9]}, "firing_order"),
    ({"total_inertia": "abc"}, "total_inertia"),
    ({"total_inertia": -1.0}, "total_inertia"),
    ({"friction": {"crank": 3}}, "friction.crank"),
    ({"friction": 3}, "friction"),
    ({"notes": [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]}, "nested"),
])
def test_an_engine_file_gets_the_bench_files_limits(tmp_path, change, match):
    p = tmp_path / "e.json"
    p.write_text(json.dumps({**_FOUR, **change}))
    with pytest.raises(_VE, match=match):
        _load(p)
    with pytest.raises(_VE, match=match):
        _load({**_FOUR, **change})  # a mapping: the same limits


@pytest.mark.parametrize("enc", ["utf-8-sig", "utf-16", "utf-32", "latin-1"])
def test_engine_files_in_any_usual_encoding(tmp_path, enc):
    p = tmp_path / "e.json"
    p.write_bytes(json.dumps({**_FOUR, "name": "Motor für Prüfstand"}, ensure_ascii=False).encode(enc))
    assert _load(p).spec.name == "Motor für Prüfstand"
    q = tmp_path / "bad.json"
    q.write_bytes(codecs.BOM_UTF16_LE + b"\x00\xd8")  # a BOM, then invalid UTF-16
    with pytest.raises(_VE, match="UTF-16"):
        _load(q)


def test_unusual_values_are_warnings(tmp_path):
    p = tmp_path / "e.json"
    p.write_text(json.dumps({**_FOUR, "compression_ratio": 30.0}))
    ef = _load(p)
    assert any("compression_ratio" in w for w in ef.warnings)
    assert not _load({**_FOUR}).warnings


def test_every_engine_file_a_command_writes_is_read_by_check_and_spec(tmp_path, capsys):
    from vsensor.cli import main
    from vsensor.io.engine import save_engine_file
    from vsensor.spec import dc13

    for name, doc in [("complete.json", dc13().to_dict()), ("complete.toml", dc13().to_dict()),
                      ("calibrated.json", {"engine": dc13().to_dict(), "calibration": {"factors": {}},
                                           "identified": {}})]:
        p = save_engine_file(tmp_path / name, doc)
        assert main(["check", str(p)]) == 0
        assert main(["spec", "--engine", str(p)]) == 0
    capsys.readouterr()
