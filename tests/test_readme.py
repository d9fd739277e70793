"""The README stays true: its Python example runs, and its two set-up commands are the ones CI runs."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def test_python_example_runs(capsys):
    code = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    mpjpe = float(re.search(r"MPJPE ([0-9.]+) mm", out).group(1))
    assert 0 < mpjpe < 100, out


def test_set_up_commands_are_the_ones_ci_runs():
    blocks = re.findall(r"```sh\n(.*?)```", README, re.S)
    assert blocks[0].strip() == "pip install . && skelfuse demo"
    assert blocks[1].strip() == "make test"
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def readme_commands() -> list[str]:
    """Every ``skelfuse ...`` command the README gives to type, as written — the shell blocks and the
    "Command line" section — with nothing left for the reader to fill in (no FILE, DIR, `...`, `|`
    or `[--option]`)."""
    section = README.split("## Command line", 1)[1].split("\n## ", 1)[0]
    spans = [" ".join(s.split()) for s in re.findall(r"`(skelfuse [^`]+)`", section)]
    for block in re.findall(r"```sh\n(.*?)```", README, re.S):
        for line in block.splitlines():
            spans += [part.strip() for part in line.split("&&") if part.strip().startswith("skelfuse ")]
    literal = [s for s in spans if not re.search(r"[A-Z]{2,}|\.\.\.|[|\[\]]|\bM\b|\bS\b", s)]
    return list(dict.fromkeys(literal))


def test_the_readmes_commands_run_as_written(tmp_path):
    """In a fresh folder, as a newcomer types them: the set-up's ``skelfuse demo`` with its default
    arguments, then every other literal command of the README in the order it shows them."""
    import shutil
    import subprocess
    import sys

    commands = readme_commands()
    assert "skelfuse demo" in commands and any(c.startswith("skelfuse simulate ") for c in commands), commands
    exe = shutil.which("skelfuse")
    prefix = [exe] if exe else [sys.executable, "-m", "skelfuse.cli"]
    for command in commands:
        done = subprocess.run(prefix + command.split()[1:], cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"{command}: exit {done.returncode}\n{done.stderr[-2000:]}"
    assert (tmp_path / "skelfuse-demo" / "results.md").exists() and (tmp_path / "s.mcap").exists()
