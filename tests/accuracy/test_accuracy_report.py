"""The command end to end: report files, numbers in the Markdown equal the measured
JSON, the README block, transport files, the Fig. 9 sweep and input errors."""

import json
import re

import numpy as np
import pytest

from reflectance6d.accuracy.grid import SceneSpec, SweepSpec, Case
from reflectance6d.accuracy.plots import plot_frames_vs_resolution
from reflectance6d.accuracy.report import README_BEGIN, README_END, fmt_err
from reflectance6d.accuracy.rigs import load_rigset
from reflectance6d.accuracy.runner import run_case
from reflectance6d.accuracy.sweep import conflict_free_frames, run_sweep
from reflectance6d.cli import main
from reflectance6d.transport_file import save_transport_npz

TINY = ["--projector", "8x8", "--camera", "12x16", "--no-sweep", "--quiet"]


def test_report_numbers_come_from_the_measurement(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text(f"# project\n\nintro\n\n{README_BEGIN}\nold numbers\n{README_END}\n\ntail\n")
    out = tmp_path / "report"
    rc = main(["bench", "accuracy", "--quick", "--scenes", "cylinder", "--methods", "brute-force", "fixed-block",
               *TINY, "--out", str(out), "--readme", str(readme)])
    assert rc == 0
    assert "4 of 4 cases ok" in capsys.readouterr().out
    data = json.loads((out / "results.json").read_text())
    recs = data["records"]
    assert [(r["method"], r["label"]) for r in recs] == [
        ("brute-force", "default"), ("brute-force", "square=2"), ("fixed-block", "default"), ("fixed-block", "block=4")]
    assert recs[0]["frames"] == 64 and recs[1]["frames"] == 16
    for name in ("pareto_cylinder.png", "pareto_all.png", "relit_cylinder.png"):
        assert (out / name).stat().st_size > 5000
    md = (out / "README.md").read_text()
    # every record's row carries its measured frames and errors
    for r in recs:
        row = next(line for line in md.splitlines() if line.startswith(f"| {r['method']} | {r['label']} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert int(cells[2]) == r["frames"]
        assert fmt_err(r["primal"]) in cells and fmt_err(r["area"]) in cells
    # the README block was replaced by the headline of the same run, the rest kept
    text = readme.read_text()
    assert text.startswith("# project\n\nintro\n\n") and text.endswith("\n\ntail\n") and "old numbers" not in text
    cell = re.search(r"\| cylinder \| – \| (\d+) · ([0-9.e+-]+ %) \| (\d+) · ([0-9.e+-]+ %) \|", text)
    assert cell, text
    assert int(cell.group(1)) == recs[0]["frames"] and cell.group(2) == fmt_err(recs[0]["primal"])
    assert int(cell.group(3)) == recs[2]["frames"] and cell.group(4) == fmt_err(recs[2]["primal"])


def test_a_transport_file_goes_through_every_requested_method(tmp_path, capsys):
    rs = load_rigset(SceneSpec("cylinder", projector=(8, 8), camera=(12, 16)))
    path = save_transport_npz(tmp_path / "rendered.npz", rs.truth("ideal")[0][0])
    # exact under the ideal profile
    spec = SceneSpec("rendered", transport_files=(str(path),))
    frs = load_rigset(spec)
    assert frs.source == "transport-file"
    rec, _ = run_case(frs, Case("brute-force", {"threshold": 0.0}, "ideal"), store=False, test_patterns=2)
    assert rec.ok and rec.primal < 1e-6 and rec.frames == 64
    # and through the command with the simulated sensor
    out = tmp_path / "rep"
    rc = main(["bench", "accuracy", "--quick", "--transport-file", str(path), "--methods", "brute-force",
               "adaptive-hierarchical", "--quiet", "--no-store", "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    assert data["scenes"]["rendered"]["source"] == "transport-file"
    assert data["sweep"] == []
    assert len(data["records"]) == 5
    for r in data["records"]:
        # a 2×2 square scan measures at half resolution: its error is the lost detail
        bound = 0.5 if r["settings"].get("square") == 2 else 0.06
        assert r["status"] == "ok" and r["primal"] < bound, r


def test_sweep_counts_frames_per_resolution(tmp_path):
    pts = run_sweep(SweepSpec(scenes=("cylinder",), resolutions=(4, 8), methods=("brute-force", "adaptive-hierarchical"),
                              brute_force_max=4, camera=(12, 16)))
    got = {(p.method, p.resolution): p for p in pts}
    assert set(got) == {("brute-force", 4), ("adaptive-hierarchical", 4), ("adaptive-hierarchical", 8)}
    assert got[("brute-force", 4)].frames == 16
    assert all(p.status == "ok" and np.isfinite(p.primal) and p.frames > 0 for p in pts)
    assert conflict_free_frames(64) == pytest.approx(13.0)
    assert plot_frames_vs_resolution(tmp_path / "f.png", pts).stat().st_size > 5000


def test_bad_inputs_fail_clearly(tmp_path, capsys):
    assert main(["bench", "accuracy", "--quick", "--scenes", "no-such-scene", "--out", str(tmp_path)]) == 2
    assert "unknown scene 'no-such-scene'" in capsys.readouterr().err
    assert main(["bench", "accuracy", "--quick", "--methods", "brute-forse", "--out", str(tmp_path)]) == 2
    assert "unknown method 'brute-forse'" in capsys.readouterr().err
    assert main(["bench", "accuracy", "--transport-file", str(tmp_path / "missing.npz"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
