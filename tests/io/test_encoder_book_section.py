"""Every block of the book's section "An angle-encoder recording" (book/recordings.md) runs
as shown, in order, in one scratch folder, and its figures hold: the encoder file imports,
the crank-only estimate is scored per cycle against the recorded cylinder."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys

from vsensor._book.runner import repo_root

ROOT = repo_root()
PAGE = ROOT / "book" / "recordings.md"


def _section() -> str:
    text = PAGE.read_text()
    start = text.index("## An angle-encoder recording")
    nxt = text.find("\n## ", start + 3)
    return text[start:] if nxt < 0 else text[start:nxt]


def _run(cmd: str, cwd) -> str:
    argv = shlex.split(cmd)
    assert argv[0] == "vsensor"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-m", "vsensor", *argv[1:]], cwd=cwd, env=env, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, f"`{cmd}` failed:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def test_encoder_section_runs_and_its_figures_hold(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"^```(python|bash)\n(.*?)^```", _section(), flags=re.S | re.M)
    assert [b[0] for b in blocks] == ["python", "bash"]
    for lang, code in blocks:
        if lang == "python":
            exec(compile(code, str(PAGE), "exec"), {"__name__": "__book__"})
        else:
            for line in code.splitlines():
                if line.split("  #")[0].strip():
                    _run(line.split("  #")[0].strip(), tmp_path)
    assert (tmp_path / "encoder.csv").read_text().splitlines()[0] == \
        "angle [deg], time [s], p_cyl1 [bar], p_int [bar], torque [N m]"
    res = json.loads(_run("vsensor score encoder.npz encoder_est.npz --json", tmp_path))
    comb = res["cylinders"]["1"]["measured"]["combustion"]
    assert abs(comb["imep_error_pct"]) < 0.5 and abs(comb["ca50_error_deg"]) < 1.0  # the page: 0.1 %, 0.5 deg
    pc = res["per_cycle_measured"]["1"]
    assert pc["n"] >= 45 and pc["rms_pct"] < 0.6 and pc["imep_corr"] > 0.9 and pc["ca50_rms_deg"] < 0.6
