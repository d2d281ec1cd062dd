"""Every calibrate subcommand has a --help."""

import pytest

from reflectance6d.cli import main

KINDS = ["board", "intrinsics", "array", "colmap", "projector", "mirrors", "handeye", "gantry"]


@pytest.mark.parametrize("kind", KINDS)
def test_help(kind, capsys):
    with pytest.raises(SystemExit) as e:
        main(["calibrate", kind, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert f"calibrate {kind}" in out and "--" in out


def test_calibrate_help_lists_every_kind(capsys):
    with pytest.raises(SystemExit):
        main(["calibrate", "--help"])
    out = capsys.readouterr().out
    for k in KINDS:
        assert k in out
