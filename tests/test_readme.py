"""Every ```python block of the README runs as shown (in a scratch folder, in order, each
block in a fresh namespace), and the README's first two commands stay the build and test
commands that ``.ci/run`` runs."""

from __future__ import annotations

import re

import pytest

from vsensor._book.runner import repo_root

ROOT = repo_root()
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"^```python\n(.*?)^```", README, flags=re.S | re.M)


def test_readme_has_python_examples():
    assert BLOCKS, "README.md has no ```python block"


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i + 1}" for i in range(len(BLOCKS))])
def test_readme_python_block_runs(code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    print(capsys.readouterr().out)


def test_readme_commands_come_first_and_match_ci():
    first = re.search(r"```bash\n(.*?)```", README, flags=re.S).group(1).splitlines()
    assert first[0].startswith('pip install -e ".[all]" && jupyter-book build . -W -n --keep-going')
    assert first[1].startswith('pip install -e ".[all]" && python -m pytest')
    ci = (ROOT / ".ci" / "run").read_text()
    assert 'pip install -e ".[all]" && python -m pytest' in ci


#: Commands that need the README's first command's output (the built book), which the
#: browser test checks on the test session's own build instead.
NEEDS_BUILT_BOOK = ("python -m vsensor._book.bookcheck _build/html",)


def test_readme_names_only_files_that_its_commands_make():
    """A README command reads only files an earlier command (or block) writes: every input
    named in a command appears as an output of an earlier one or of ``--example``."""
    from vsensor._book.commands import bash_blocks, command_lines
    from vsensor.testcell.examples import example_files

    made = set()
    for block in bash_blocks(README)[1:]:
        for cmd in command_lines(block):
            argv = cmd.split()
            if "--example" in argv:
                made.update(example_files(argv[argv.index("--example") + 1]))
            for flag in ("-o", "--save-engine", "--raw-pickup"):
                if flag in argv:
                    out = argv[argv.index(flag) + 1].rstrip("/")
                    assert out not in made or "--force" in argv, f"README: `{cmd}` writes {out} a second time"
                    made.add(out)
            if argv[0] == "vsensor" and argv[1] in ("check", "torque", "estimate", "score", "import", "identify",
                                                     "calibrate"):
                inputs = [a for a in argv[2:] if re.search(r"\.(npz|tsv|csv|mf4|toml|json)$|/$", a)
                          and argv[argv.index(a) - 1] not in ("-o", "--save-engine")]
                missing = [a for a in inputs if a.rstrip("/") not in made and not a.startswith("rec/")]
                assert not missing, f"README: `{cmd}` reads {missing}, which no earlier command writes"


@pytest.mark.slow  # runs the test cell and the estimators, a few minutes
def test_readme_commands_run_in_order(tmp_path):
    """Every command of the README's ```bash blocks after the first (the build and test
    commands) runs as written, in order, in one scratch folder, as a reader following the
    README from the repository root does, and none prints a warning or an error of ours."""
    from vsensor._book.commands import bash_blocks, command_lines, output_warnings, run_command

    ran = 0
    for block in bash_blocks(README)[1:]:
        for cmd in command_lines(block):
            if cmd in NEEDS_BUILT_BOOK:
                continue
            r = run_command(cmd, tmp_path, ROOT)
            assert r.returncode == 0, f"README: `{cmd}` failed:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
            warned = output_warnings(r.stdout + "\n" + r.stderr)
            assert not warned, f"README: the example `{cmd}` trips our own checks: {warned}"
            ran += 1
    assert ran >= 20
