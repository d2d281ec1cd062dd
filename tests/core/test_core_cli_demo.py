"""The demo end to end through the console entry point."""

import numpy as np

from reflectance6d.cli import main
from reflectance6d.images import read_exr


def test_demo_writes_primal_and_dual(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--projector", "12x12", "--camera", "12x16", "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    for name in ("primal", "dual"):
        assert (out / f"{name}.png").stat().st_size > 0
        assert str(out / f"{name}.exr") in text
    primal = read_exr(out / "primal.exr")
    dual = read_exr(out / "dual.exr")
    assert primal.shape == (12, 16, 3) and dual.shape == (12, 12, 3)
    assert np.all(np.isfinite(dual)) and dual.max() > 0
    assert "max |T - T_true| = " in text
    # the capture was stored as a field and relit from it
    from reflectance6d.store import FieldStore

    field = FieldStore.open(out / "field.r6d")
    assert field.positions() == [0]
    relit = read_exr(out / "dual_from_field.exr")
    # float16 storage: the relit dual agrees with the in-memory dual to ~1e-3
    assert np.linalg.norm(relit - dual) / np.linalg.norm(dual) < 2e-3
    # running the demo again replaces its own field
    assert main(["demo", "--projector", "8x8", "--camera", "8x8", "--out", str(out), "--quiet"]) == 0


def test_bad_resolution_is_refused(capsys):
    import pytest

    with pytest.raises(SystemExit):
        main(["demo", "--projector", "12by12"])
    assert "is not HEIGHTxWIDTH" in capsys.readouterr().err
