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
