"""The command line starts at once: ``import vsensor.cli`` and ``vsensor --help`` load none of
the heavy dependencies and no subcommand module, a command loads only its own module, and
the help and the output look as they did before the commands were loaded lazily.

The imports are observed in fresh interpreters (``sys.modules`` of this test process holds
whatever the other tests imported).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import vsensor.cli as cli

ROOT = Path(__file__).resolve().parents[2]

#: Modules that cost a command a second or more of CPU to import (python-control, matplotlib,
#: scipy.optimize) or are optional (asammdf, dask, distributed); none is loaded by
#: ``import vsensor.cli``.
HEAVY = ("control", "matplotlib", "scipy.optimize", "asammdf", "dask", "distributed")

#: What the quick commands (``--help``, ``spec``, ``check``) load none of: the heavy modules
#: and the rest of SciPy's costly parts (scipy.signal alone is 0.4 s of CPU), the test cell
#: and the progress bars. A command that needs one imports it where it computes.
NOT_FOR_QUICK_COMMANDS = HEAVY + ("scipy.signal", "scipy.interpolate", "scipy.linalg", "scipy.ndimage",
                                  "tqdm", "vsensor.testcell", "vsensor.estimators")

#: ``vsensor --help`` as the eagerly loading command line printed it: command and help line.
EXPECTED_HELP = [
    ("spec", "print the engine specification (Table 3.1) with sources"),
    ("modes", "natural frequencies and mode shapes of the crankshaft model"),
    ("simulate", "simulate working points with the synthetic test cell"),
    ("check", "validate working-point files"),
    ("torque", "T_CAD vs rigid-body and dynamic crankshaft model errors"),
    ("estimate", "estimate cylinder pressures from the crank-angle sensor"),
    ("score", "errors of an estimate file against measured / true pressures"),
    ("import", "import a recording (raw pickup, edge times, MDF4) into a bench file"),
    ("identify", "inertia, friction (run-down), TDC offset, exponent (motored) and the wheel's tooth offsets "
                 "into a new engine file"),
    ("batch", "estimate many recordings in parallel (local or Dask)"),
    ("calibrate", "identify the engine's mechanics from several bench files"),
]

#: The keys of ``vsensor spec --json`` as the eagerly loading command line printed them.
EXPECTED_SPEC_KEYS = {
    "spec": ["name", "n_cyl", "bore", "stroke", "conrod_length", "compression_ratio", "firing_order", "tdc_deg",
             "crankcase_pressure", "m_piston", "m_rod", "rod_cg_to_big_end", "crankshaft_inertia",
             "damper_inertia", "front_inertia", "flywheel_inertia", "stiffness", "relative_damping",
             "absolute_damping", "friction", "auxiliaries", "load"],
    "derived": ["crank_radius", "piston_area", "displacement", "displacement_dm3", "clearance_volume", "m_osc",
                "m_rot_per_cyl", "throw_inertia", "node_names", "node_inertias", "total_inertia"],
    "units": ["crank_radius", "piston_area", "displacement", "displacement_dm3", "clearance_volume", "m_osc",
              "m_rot_per_cyl", "throw_inertia", "node_inertias", "total_inertia"],
    "sources": ["n_cyl", "bore", "stroke", "conrod_length", "compression_ratio", "firing_order", "tdc_deg",
                "crankcase_pressure", "m_piston", "m_rod", "rod_cg_to_big_end", "crankshaft_inertia",
                "damper_inertia", "front_inertia", "flywheel_inertia", "stiffness", "relative_damping",
                "absolute_damping", "friction", "auxiliaries", "load"],
}

#: Run in a fresh interpreter: the command line of argv (if any), then one JSON line with
#: the heavy modules and the command modules it loaded.
_PROBE = """
import json, sys
import vsensor.cli as cli
argv = json.loads(sys.argv[1])
rc = None
if argv is not None:
    try:
        rc = cli.main(argv)
    except SystemExit as e:
        rc = e.code
sys.stdout.flush()
print("\\n" + json.dumps({"rc": rc, "heavy": [m for m in HEAVY if m in sys.modules],
                          "quick": [m for m in QUICK if m in sys.modules],
                          "commands": [m for m in cli.COMMAND_MODULES if m in sys.modules]}))
""".replace("HEAVY", repr(HEAVY)).replace("QUICK", repr(NOT_FOR_QUICK_COMMANDS))


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env["COLUMNS"] = "100"
    return env


def _probe(argv=None) -> tuple[str, dict]:
    """(printed text, loaded modules) of ``vsensor ARGV`` (or of the import alone) in a fresh process."""
    res = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(argv)], capture_output=True, text=True,
                         env=_env(), cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    text, _, last = res.stdout.rstrip("\n").rpartition("\n")
    return text, json.loads(last)


def test_importing_the_command_line_loads_no_heavy_dependency():
    _, loaded = _probe()
    assert loaded["heavy"] == [], f"import vsensor.cli loaded {loaded['heavy']}"
    assert loaded["commands"] == [], f"import vsensor.cli loaded the command modules {loaded['commands']}"


def test_importing_the_package_loads_no_heavy_dependency():
    res = subprocess.run([sys.executable, "-c", "import sys, json, vsensor; print(json.dumps("
                          f"[m for m in {HEAVY!r} + ('vsensor.models', 'vsensor.io') if m in sys.modules]))"],
                         capture_output=True, text=True, env=_env(), cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout) == []


def test_help_lists_every_command_with_its_help_line_and_loads_none():
    text, loaded = _probe(["--help"])
    assert loaded["rc"] == 0 and loaded["heavy"] == [] and loaded["commands"] == []
    flat = " ".join(text.split())
    positions = []
    for name, line in EXPECTED_HELP:
        assert f" {name} {line} " in flat + " ", f"vsensor --help lost '{name}  {line}'"
        positions.append(flat.index(f" {name} {line}"))
    assert positions == sorted(positions), "vsensor --help lists the commands in another order"
    assert flat.startswith("usage: vsensor [-h] COMMAND ...")


def test_a_command_help_loads_only_that_command_module():
    text, loaded = _probe(["spec", "--help"])
    assert loaded["rc"] == 0 and loaded["commands"] == ["vsensor.cli.models"]
    assert text.startswith("usage: vsensor spec")
    # python-control waits for state_space(), SciPy for the functions that compute with it
    assert loaded["heavy"] == [] and loaded["quick"] == []


@pytest.mark.parametrize("argv", [["--help"], ["spec"], ["spec", "--json"], ["check", "{bench}"],
                                  ["check", "--truth", "{bench}"]])
def test_the_quick_commands_load_no_heavy_module(argv, tmp_path):
    """``--help``, ``spec`` and ``check`` (of a valid 3-cycle working point, the truth too)
    run to the end without loading python-control, matplotlib, SciPy's optimize, signal,
    interpolate, linalg or ndimage, asammdf, dask, the test cell or an estimator."""
    from builders import make_bench, make_truth

    from vsensor.io.bench import save_working_point

    bench = make_bench(n_cycles=3)
    path, _ = save_working_point(bench, make_truth(bench), tmp_path / "wp.npz")
    text, loaded = _probe([a.format(bench=path) for a in argv])
    assert loaded["rc"] == 0, text
    assert loaded["quick"] == [], f"vsensor {' '.join(argv)} loaded {loaded['quick']}"
    if argv[0] == "check":
        assert text.startswith("wp.npz: 1200 rpm, load 50 %, 3 cycles") and loaded["commands"] == ["vsensor.cli.check"]


def test_check_of_a_bad_file_loads_no_heavy_module(tmp_path):
    """The error path of ``check`` (a file that is no bench file) stays as light as the good one."""
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    text, loaded = _probe(["check", str(bad)])
    assert loaded["rc"] == 2 and loaded["quick"] == []


def test_an_unknown_command_names_every_command_and_loads_none():
    res = subprocess.run([sys.executable, "-m", "vsensor", "nosuch"], capture_output=True, text=True,
                         env=_env(), cwd=ROOT, timeout=120)
    assert res.returncode == 2
    names = ", ".join(repr(n) for n, _ in EXPECTED_HELP)
    assert f"invalid choice: 'nosuch' (choose from {names})" in res.stderr


def test_spec_json_is_unchanged():
    text, loaded = _probe(["spec", "--json"])
    assert loaded["rc"] == 0 and loaded["commands"] == ["vsensor.cli.models"]
    report = json.loads(text)
    assert list(report) == list(EXPECTED_SPEC_KEYS)
    for section, keys in EXPECTED_SPEC_KEYS.items():
        assert list(report[section]) == keys, section
    assert report["derived"]["displacement_dm3"] == pytest.approx(12.742299802960204, rel=1e-12)
    assert report["derived"]["total_inertia"] == pytest.approx(3.001063529411765, rel=1e-12)


def test_the_command_table_is_what_the_modules_register():
    """:data:`vsensor.cli.COMMANDS` (what ``--help`` shows without loading the modules) names,
    in order, each command its module registers, with the help line the module gives it."""
    import argparse

    registered = []
    for module in cli.COMMAND_MODULES:
        sub = argparse.ArgumentParser(prog="vsensor").add_subparsers()
        cli.load_command_module(module).register(sub)
        registered += [(a.dest, module, a.help) for a in sub._choices_actions]
    assert registered == [(name, module, line) for name, (module, line) in cli.COMMANDS.items()]
    assert [(n, line) for n, (_, line) in cli.COMMANDS.items()] == EXPECTED_HELP


def test_a_parser_looked_up_is_the_one_that_parses():
    """A command's parser taken from ``choices`` (and changed) is the parser the command line
    then uses; looking one up loads only its module's commands."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert list(sub.choices) == [n for n, _ in EXPECTED_HELP]
    spec = sub.choices["spec"]
    assert spec.prog == "vsensor spec"
    assert sub.choices._pending == set(cli.COMMANDS) - {"spec", "modes"}
    spec.set_defaults(func=lambda args: 7)
    assert parser.parse_args(["spec"]).func(None) == 7
    assert "calibrate" in sub.choices and sub.choices.get("nosuch") is None
