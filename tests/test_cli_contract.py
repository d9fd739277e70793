"""The command line's contract, command by command: a missing file, a file of the wrong kind and a
bad option value each end in one line on stderr that names the problem ("skelfuse CMD: error: ..."),
exit status 2 (a usage or input error; argparse's own usage errors too) and no traceback. (A reader
that leaves, ``| head``, is tested in test_io_cli.py.)"""

from __future__ import annotations

import pytest

from skelfuse.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("contract")
    (d / "notes.txt").write_text("not a recording\n")
    (d / "empty.mcap").write_bytes(b"")
    return d


CASES = [
    # (argv with {d} for the folder, what the message must name)
    (["info", "{d}/none.mcap"], "none.mcap"),
    (["info", "{d}/notes.txt"], "notes.txt"),
    (["info", "{d}/empty.mcap"], "empty.mcap"),
    (["convert", "{d}/none.mcap", "{d}/out.mcap"], "none.mcap"),
    (["convert", "{d}/notes.txt", "{d}/out.mcap"], "notes.txt"),
    (["calibrate", "skeletons", "{d}/none_a", "{d}/none_b", "-o", "{d}/rig.json"], "none_a"),
    (["calibrate", "check", "--rig", "{d}/none.json", "{d}/none_a", "{d}/none_b"], "none"),
    (["train", "{d}/none.mcap", "-o", "{d}/m.safetensors"], "none.mcap"),
    (["train", "sim:walk:1", "-o", "{d}/m.safetensors", "--hidden", "wide"], "--hidden"),
    (["evaluate", "--session", "{d}/none.mcap"], "none.mcap"),
    (["evaluate", "--model", "{d}/notes.txt", "--session", "sim:walk:1"], "notes.txt"),
    (["evaluate", "--real", "{d}", "-o", "{d}/out"], "contract"),
    (["evaluate", "--real", "{d}/none", "-o", "{d}/out"], "none"),
    (["evaluate", "--session", "sim:walk:1", "--network", "-o", "{d}/out"], "--network"),
    (["export", "csv", "{d}/none.mcap", "-o", "{d}/out.csv"], "none.mcap"),
    (["view", "{d}/none.mcap", "-o", "{d}/v.png"], "none.mcap"),
    (["view", "sim:walk:1", "--rig", "{d}/none.json", "-o", "{d}/v.png"], "none.json"),
    (["simulate", "--motion", "moonwalk", "--seconds", "1", "-o", "{d}/s.mcap"], "moonwalk"),
    (["simulate", "--motion", "walk", "--seconds", "1", "-o", "{d}/s.txt"], "s.txt"),
    (["serve", "--rig", "{d}/none.json"], "none.json"),
    (["capture", "--camera", "0", "--server", "tcp://127.0.0.1:1", "--source", "replay", "{d}/none.mcap"], "none.mcap"),
    (["simulate", "--seconds", "soon", "-o", "{d}/s.mcap"], "--seconds"),
]


@pytest.mark.parametrize("argv, names", CASES, ids=[" ".join(a[:2]) + f" [{i}]" for i, (a, _) in enumerate(CASES)])
def test_a_bad_argument_is_one_line_naming_it(files, capsys, argv, names):
    argv = [a.format(d=files) for a in argv]
    try:
        status = main(argv)
    except SystemExit as e:  # argparse's usage errors
        status = e.code
    err = capsys.readouterr().err
    assert status == 2, (argv, status, err)
    assert "Traceback" not in err
    # A progress bar may stand above it (stderr is the bars' too): the error is the one line that
    # says "error", on its own after the bar's carriage returns, and names what is wrong.
    errors = [line.split("\r")[-1] for line in err.split("\n") if ": error: " in line]
    assert len(errors) == 1, err
    assert errors[0].startswith(f"skelfuse {argv[0]}"), err
    assert names in errors[0], (names, err)
