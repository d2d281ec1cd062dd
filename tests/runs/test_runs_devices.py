"""Capture runs on real-device rigs (``rig: {kind: devices, config: RIG.yaml}``), without hardware.

The devices are the in-memory fakes of :mod:`rig.devices.fakes`, registered for these
tests as the rig-config backend ``fake`` (projector and cameras; see ``fake_backends``):
a camera's image is a known linear function of the pattern, ``E = T · emitted``, so the
field the ``reflectance6d capture`` CLI writes must hold exactly ``T``. The same run
goes through ``open_rig``, the synchronisation wrappers and the DeviceRig's HDR bracket
and black frame as a real rig. A second part runs the real display path
(datasets/rigs/virtual-screen.yaml) on a tiny Xvfb screen, skipped without Xvfb.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from runs_helpers import HERE, assert_fields_equal, field_arrays

from capture.run_config import load_run_config, load_run_configs, parse_run_config
from capture.run_session import RunSession
from reflectance6d.errors import ConfigError
from rig.devices.fakes import FakeCamera, FakeProjector

REPO = HERE.parents[1]
PROJ = (4, 5)  # the fake projector (H, W); the fake cameras have the same shape
N = PROJ[0] * PROJ[1]

# ---------------------------------------------------------------------------------------
# the test-only backend "fake": a FakeProjector and FakeCameras that see it through a
# known transport. Settings dataclasses follow the convention of the real backends (the
# rig config's section keys are their fields).

_PROJECTORS: dict[str, "LinkedFakeProjector"] = {}
OPENED: list = []  # every fake device opened, in order
INTERRUPT = {"after_captures": None, "captures": 0}  # KeyboardInterrupt injection (camera 0)
AMBIENT = {"light": lambda: 0.0}  # extra uniform irradiance the cameras see (e.g. from the gantry's pose)


def known_transport(kind: str) -> np.ndarray:
    """(N camera pixels, N projector pixels) of a fake camera's ``transport`` setting."""
    eye = np.eye(N)
    if kind == "identity":  # pixel j: 0.5 on camera pixel j, 0.25 on pixel j + 1 (cyclic)
        return 0.5 * eye + 0.25 * np.roll(eye, 1, axis=0)
    if kind == "flipped":  # pixel j: 0.75 on camera pixel N - 1 - j
        return 0.75 * eye[::-1]
    raise ConfigError(f"fake camera transport {kind!r}; expected 'identity' or 'flipped'")


@dataclass
class FakeProjectorSettings:
    shape: tuple = PROJ
    link: str = "p"


class LinkedFakeProjector(FakeProjector):
    def __init__(self, settings: FakeProjectorSettings):
        super().__init__(tuple(settings.shape), 1, bits=None)
        self.closed = False
        _PROJECTORS[settings.link] = self
        OPENED.append(self)

    def close(self):
        self.closed = True


@dataclass
class FakeCameraSettings:
    link: str = "p"
    transport: str = "identity"
    gain_dn: float = 4000.0
    dark_dn: float = 20.0
    bits: int = 16
    exposure: bool = True  # False: like a screen grab, the exposure cannot be set


class LinkedFakeCamera(FakeCamera):
    def __init__(self, settings: FakeCameraSettings):
        proj = _PROJECTORS[settings.link]
        t = known_transport(settings.transport)
        shape = proj.shape

        def light():
            e = t @ proj.emitted().reshape(N)
            return (e + AMBIENT["light"]()).reshape(shape + (1,))

        super().__init__(shape, 1, light=light, gain_dn=settings.gain_dn, dark_dn=settings.dark_dn,
                         bits=settings.bits)
        if not settings.exposure:
            self._report("exposure", "unsupported", "this fake camera has no exposure control")
        self.index = sum(isinstance(d, LinkedFakeCamera) for d in OPENED)
        OPENED.append(self)

    def capture(self):
        if self.index == 0 and INTERRUPT["after_captures"] is not None:
            INTERRUPT["captures"] += 1
            if INTERRUPT["captures"] > INTERRUPT["after_captures"]:
                INTERRUPT["after_captures"] = None
                raise KeyboardInterrupt  # Ctrl-C in the middle of a position
        return super().capture()

    @property
    def closed(self):
        return self._closed


@pytest.fixture()
def fake_backends(monkeypatch):
    """Register backend ``fake`` for projector and cameras (this test module's classes)."""
    from rig.devices import config

    monkeypatch.setitem(config.PROJECTOR_BACKENDS, "fake", (__name__, "FakeProjectorSettings", "LinkedFakeProjector"))
    monkeypatch.setitem(config.CAMERA_BACKENDS, "fake", (__name__, "FakeCameraSettings", "LinkedFakeCamera"))
    _PROJECTORS.clear()
    OPENED.clear()
    INTERRUPT.update(after_captures=None, captures=0)
    AMBIENT["light"] = lambda: 0.0
    yield
    _PROJECTORS.clear()
    OPENED.clear()


def _fake_rig_yaml(path: Path, *, cameras=("identity", "flipped"), exposures=(0.02,), gain_dn=4000.0,
                   exposure=True) -> Path:
    rig = {
        "name": "fake-array",
        "projector": {"backend": "fake", "shape": list(PROJ)},
        "cameras": [{"backend": "fake", "transport": c, "gain_dn": gain_dn, **({} if exposure else {"exposure": False})}
                    for c in cameras],
        "exposures_s": list(exposures),
        "black_frames": 2,
        "output_scale": 1.0 / gain_dn,  # radiance DN/s → irradiance
        "sync": {"latency_s": 0.0, "stale_timeout_s": 0.2},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(rig, sort_keys=False))
    return path


def _run_yaml(folder: Path, rig_rel: str, **extra) -> Path:
    run = {
        "name": "fake-devices",
        "rig": {"kind": "devices", "config": rig_rel},
        "method": {"name": "brute-force", "settings": {"threshold": 0.0}},
        "output": {"field": "out/field.r6d", "value_dtype": "float32"},
        **extra,
    }
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "run.yaml"
    path.write_text(yaml.safe_dump(run, sort_keys=False))
    return path


def _cli(*args) -> int:
    from reflectance6d.cli import main

    return main(["capture", *map(str, args), "--quiet"])


def _dense(store, position: int) -> list[np.ndarray]:
    return [t.to_full().to_dense().reshape(N, N) for t in store.read_position(position)]


def _assert_all_closed():
    assert OPENED, "no fake device was opened"
    assert all(d.closed for d in OPENED), [type(d).__name__ for d in OPENED if not d.closed]


# ---------------------------------------------------------------------------------------
# configuration


def test_example_run_file_parses_and_names_the_lab_rig():
    path = REPO / "datasets" / "runs" / "real-rig-example.yaml"
    (cfg,) = load_run_configs(path)
    assert cfg.rig.kind == "devices"
    assert cfg.rig.config == (REPO / "datasets" / "rigs" / "lab-genicam.yaml").resolve()
    assert cfg.rig.devices.name == "lab-genicam" and cfg.rig.devices.cameras[0]["backend"] == "genicam"
    assert cfg.positioner.kind == "none"
    session = RunSession(cfg)  # builds without touching hardware
    assert len(session.positions) == 1 and not session.moving and session.rig is None
    assert session.devices_config().exposures_s == tuple(cfg.hdr["exposures_s"])
    assert len(cfg.digest()) == 24


def _base(tmp_path) -> dict:
    _fake_rig_yaml(tmp_path / "rigs" / "fake.yaml")
    return {"name": "t", "rig": {"kind": "devices", "config": "rigs/fake.yaml"},
            "method": {"name": "brute-force"}, "output": {"field": "out/f.r6d"}}


@pytest.mark.parametrize("change, message", [
    ({"rig": {"kind": "devices", "config": "rigs/fake.yaml", "colour": 1}}, r"run.rig: unknown key\(s\) \['colour'\]"),
    ({"rig": {"kind": "devices", "config": "rigs/fake.yaml", "scene": "gantry"}},
     r"run.rig.scene belongs to kind 'scene', not 'devices'"),
    ({"rig": {"kind": "devices", "config": "rigs/fake.yaml", "files": ["a.npz"]}},
     r"run.rig.files belongs to kind 'transports'"),
    ({"rig": {"kind": "devices"}}, r"run.rig.config=None must be the path of a rig config"),
    ({"rig": {"kind": "devices", "config": "rigs/none.yaml"}}, r"run.rig.config: 'rigs/none.yaml' does not exist"),
    ({"rig": {"kind": "scene", "scene": "gantry", "config": "rigs/fake.yaml"}},
     r"run.rig.config belongs to kind 'devices', not 'scene'"),
    ({"rig": {"kind": "robot"}}, r"run.rig.kind='robot'; expected one of \['scene', 'transports'\] .*'devices'"),
])
def test_devices_rig_is_validated_like_the_rest(tmp_path, fake_backends, change, message):
    data = {**_base(tmp_path), **change}
    with pytest.raises(ConfigError, match=message):
        parse_run_config(data, base_dir=tmp_path)


def test_a_bad_rig_config_is_named(tmp_path, fake_backends):
    data = _base(tmp_path)
    rig = yaml.safe_load((tmp_path / "rigs" / "fake.yaml").read_text())
    rig["cameras"][0]["exposure_time"] = 1
    (tmp_path / "rigs" / "fake.yaml").write_text(yaml.safe_dump(rig))
    message = r"run.rig.config: .*fake.yaml: cameras\[0\]: unknown key\(s\) \['exposure_time'\]"
    with pytest.raises(ConfigError, match=message):
        parse_run_config(data, base_dir=tmp_path)


@pytest.mark.parametrize("change, message", [
    ({"positioner": {"kind": "simulated"}}, r"'simulated' needs a scene rig"),
    ({"positions": {"stations": [[0.0, 0.0, 0.0]]}}, r"without a positioner is one position"),
    ({"positions": {"stations": "scene"}}, r"a devices rig has no scene"),
    ({"positioner": {"kind": "gantry", "port": "/dev/null", "workspace": {"min": [0, 0, 0], "max": [1, 1, 1]}}},
     r"'gantry' needs run.positions"),
    ({"positioner": {"kind": "gantry", "port": "/dev/null", "workspace": {"min": [0, 0, 0], "max": [1, 1, 1]}},
      "positions": {"stations": [[0, 0, 0, 0, 0, 0]]}}, r"'gantry' positioner takes targets of 3 numbers"),
])
def test_devices_rig_positions_and_positioners(tmp_path, fake_backends, change, message):
    cfg = parse_run_config({**_base(tmp_path), **change}, base_dir=tmp_path)
    with pytest.raises(ConfigError, match=message):
        RunSession(cfg)


def test_digest_covers_the_rig_config_content_not_its_path(tmp_path, fake_backends):
    d0 = parse_run_config(_base(tmp_path), base_dir=tmp_path).digest()
    # the same content elsewhere: same digest
    shutil.copy(tmp_path / "rigs" / "fake.yaml", tmp_path / "moved.yaml")
    moved = {**_base(tmp_path), "rig": {"kind": "devices", "config": str(tmp_path / "moved.yaml")}}
    assert parse_run_config(moved, base_dir=tmp_path).digest() == d0
    # a changed rig config, or another HDR bracket: another digest
    base = _base(tmp_path)
    _fake_rig_yaml(tmp_path / "rigs" / "fake.yaml", gain_dn=2000.0)
    d1 = parse_run_config(base, base_dir=tmp_path).digest()
    assert d1 != d0
    hdr = {**base, "hdr": {"exposures_s": [0.01, 0.04]}}
    assert parse_run_config(hdr, base_dir=tmp_path).digest() not in (d0, d1)


# ---------------------------------------------------------------------------------------
# capture through the CLI


def test_cli_captures_the_known_transport_and_resumes_after_ctrl_c(tmp_path, fake_backends, monkeypatch, capsys):
    from reflectance6d.store import FieldStore

    truth = [known_transport("identity"), known_transport("flipped")]
    _fake_rig_yaml(tmp_path / "rigs" / "fake.yaml", exposures=(0.02,))
    hdr = {"hdr": {"exposures_s": [0.01, 0.04]}}  # replaces the rig config's bracket
    ref = _run_yaml(tmp_path / "ref", "../rigs/fake.yaml", **hdr)
    part = _run_yaml(tmp_path / "part", "../rigs/fake.yaml", **hdr)

    # uninterrupted
    monkeypatch.chdir(tmp_path / "ref")
    assert _cli(ref) == 0
    assert f"1 position(s) captured, 0 already in the field, 1 in all; {N} frames acquired" in capsys.readouterr().out
    _assert_all_closed()
    assert len(OPENED) == 3  # one projector, two cameras: opened once for the run
    store = FieldStore.open(tmp_path / "ref" / "out" / "field.r6d")
    assert store.positions() == [0] and store.views(0) == [0, 1]
    for got, want in zip(_dense(store, 0), truth):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    assert store.calibration(0) == {}  # a rig config holds no calibration
    meta = store.capture_meta(0)
    assert meta["frames"] == N and meta["replayed_frames"] == 0
    assert meta["rig"]["rig"] == "fake-array" and meta["rig"]["exposures_s"] == [0.01, 0.04]
    assert [c["exposure_s"] for c in meta["rig"]["cameras"]] == [0.04, 0.04]  # the bracket ran
    assert meta["rig"]["sync"]["stats"]["patterns"] >= N
    assert store.meta["rig"]["rig_kind"] == "devices" and store.meta["rig"]["rig_name"] == "fake-array"
    assert store.meta["rig"]["devices"]["cameras"][0]["backend"] == "LinkedFakeCamera"
    reference = field_arrays(tmp_path / "ref" / "out" / "field.r6d")

    # Ctrl-C in the middle of the position: 2 black brackets (2 exposures each) are 4
    # captures of camera 0, each frame 2 more; interrupt during frame 8's bracket
    OPENED.clear()
    monkeypatch.chdir(tmp_path / "part")
    INTERRUPT.update(after_captures=4 + 2 * 7 + 1, captures=0)
    assert _cli(part) == 130
    assert "interrupted" in capsys.readouterr().err
    _assert_all_closed()
    journal = tmp_path / "part" / "out" / "field.r6d.journal"
    assert journal.is_dir() and FieldStore.open(tmp_path / "part" / "out" / "field.r6d").positions() == []
    assert "KeyboardInterrupt" in (tmp_path / "part" / "out" / "field.r6d.log").read_text()

    OPENED.clear()
    assert _cli(part, "--resume") == 0
    out = capsys.readouterr().out
    assert f"{N - 7} frames acquired, 7 replayed from the journal" in out, out
    _assert_all_closed()
    assert not journal.exists()
    assert_fields_equal(field_arrays(tmp_path / "part" / "out" / "field.r6d"), reference)
    assert FieldStore.open(tmp_path / "part" / "out" / "field.r6d").capture_meta(0)["replayed_frames"] == 7


def test_changed_rig_config_does_not_resume_into_the_old_field(tmp_path, fake_backends, monkeypatch, capsys):
    rig = _fake_rig_yaml(tmp_path / "fake.yaml")
    run = _run_yaml(tmp_path, "fake.yaml")
    monkeypatch.chdir(tmp_path)
    INTERRUPT.update(after_captures=10, captures=0)
    assert _cli(run) == 130
    capsys.readouterr()
    _fake_rig_yaml(rig, gain_dn=2000.0)  # another field of light
    OPENED.clear()
    assert _cli(run, "--resume") == 2
    assert "another run configuration" in capsys.readouterr().err
    _assert_all_closed()


def test_hdr_that_does_not_fit_the_devices_is_refused(tmp_path, fake_backends, monkeypatch, capsys):
    _fake_rig_yaml(tmp_path / "fake.yaml", cameras=("identity", "flipped"), exposure=False)
    run = _run_yaml(tmp_path, "fake.yaml", hdr={"exposures_s": [0.01, 0.04]})
    monkeypatch.chdir(tmp_path)
    # the cameras lack exposure control: the bracket is refused when the rig
    # opens, before the field or the journal exists, and the devices opened so far are closed
    assert _cli(run) == 2
    err = capsys.readouterr().err
    assert "run.hdr.exposures_s=[0.01, 0.04] replaces exposures_s=[0.02] of the rig config" in err, err
    assert "cameras[0] (fake) cannot set its exposure" in err
    assert not (tmp_path / "out" / "field.r6d").exists() and not (tmp_path / "out" / "field.r6d.journal").exists()
    _assert_all_closed()
    # one exposure is fine for such a camera
    OPENED.clear()
    run = _run_yaml(tmp_path, "fake.yaml", hdr={"exposures_s": [0.04]})
    assert _cli(run) == 0
    _assert_all_closed()


def test_a_device_error_mid_position_closes_the_devices_and_keeps_the_journal(tmp_path, fake_backends, monkeypatch,
                                                                              capsys):
    from reflectance6d.errors import DeviceError

    _fake_rig_yaml(tmp_path / "fake.yaml")
    run = _run_yaml(tmp_path, "fake.yaml")
    monkeypatch.chdir(tmp_path)
    calls = {"n": 0}
    original = LinkedFakeCamera.capture

    def flaky(self):
        calls["n"] += 1
        if calls["n"] == 12:
            raise DeviceError("cable pulled")
        return original(self)

    monkeypatch.setattr(LinkedFakeCamera, "capture", flaky)
    assert _cli(run) == 2
    assert "cable pulled" in capsys.readouterr().err
    _assert_all_closed()
    assert (tmp_path / "out" / "field.r6d.journal").is_dir()
    monkeypatch.setattr(LinkedFakeCamera, "capture", original)
    OPENED.clear()
    assert _cli(run, "--resume") == 0
    assert "replayed from the journal" in capsys.readouterr().out
    _assert_all_closed()


def test_gantry_moves_the_devices_rig_position_by_position(tmp_path, fake_backends):
    """A gantry (fake GRBL on a pty) carries the cameras; the ambient light depends on
    where it is, so each position's black frame must be measured there."""
    from fake_grbl import FakeGrbl

    from capture.run import run_capture
    from reflectance6d.commands.capture import open_field_sink
    from reflectance6d.store import FieldStore

    _fake_rig_yaml(tmp_path / "fake.yaml", cameras=("identity",))
    stations = [[0.1, 0.0, 0.0], [0.3, 0.1, 0.05]]
    with FakeGrbl() as g:
        AMBIENT["light"] = lambda: 0.2 * g.pos[0] / 100.0  # mm → 0.2 per 100 mm of x
        run = _run_yaml(tmp_path, "fake.yaml", positioner={
            "kind": "gantry", "port": g.port, "feed_m_s": 0.05, "startup_timeout_s": 1.0,
            "workspace": {"min": [0.0, 0.0, 0.0], "max": [0.5, 0.5, 0.2], "max_speed_m_s": 0.1}},
            positions={"stations": stations}, output={"field": str(tmp_path / "f.r6d"), "value_dtype": "float32"})
        cfg = load_run_config(run)
        report = run_capture(cfg, open_field_sink(cfg), progress=False)
    assert report.complete and [p.position for p in report.captured] == [0, 1]
    _assert_all_closed()
    assert len(OPENED) == 2  # opened once for both positions
    store = FieldStore.open(tmp_path / "f.r6d")
    for k, st in enumerate(stations):
        (got,) = _dense(store, k)
        np.testing.assert_allclose(got, known_transport("identity"), rtol=0, atol=1e-5)
        cal = store.calibration(k)
        assert set(cal) == {"positioner"}
        np.testing.assert_allclose(cal["positioner"]["reading"], st, atol=1e-6)
        assert store.capture_meta(k)["rig"]["rig"] == "fake-array"


# ---------------------------------------------------------------------------------------
# the real display path: projector = an Xvfb screen, camera = a grab of that screen


@pytest.fixture()
def tiny_xvfb():
    """A private 8×6 Xvfb screen (48 projector pixels); skipped where it cannot run."""
    pytest.importorskip("pygame", reason="pygame-ce (the 'display' extra / dev group) is not installed")
    pytest.importorskip("mss", reason="mss (the 'screengrab' extra / dev group) is not installed")
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (run .ci/install-xvfb, or apt-get install xvfb); "
                    "the virtual-screen rig cannot be tested without an X server")
    r, w = os.pipe()
    proc = subprocess.Popen([exe, "-displayfd", str(w), "-screen", "0", "8x6x24", "-nolisten", "tcp", "-noreset"],
                            pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.close(w)
    num, deadline = b"", time.monotonic() + 15
    while not num.endswith(b"\n") and time.monotonic() < deadline:
        chunk = os.read(r, 16)
        if not chunk:
            break
        num += chunk
    os.close(r)
    if not num.strip():
        proc.kill()
        pytest.skip(f"Xvfb did not start: {proc.stderr.read().decode(errors='replace')[:300]}")
    try:
        yield f":{int(num)}"
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()


def _cli_subprocess(args, cwd, display):
    env = {**os.environ, "DISPLAY": display}
    return subprocess.run([sys.executable, "-m", "reflectance6d.cli", "capture", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_virtual_screen_rig_through_the_cli_recovers_the_identity(tmp_path, tiny_xvfb):
    from reflectance6d.store import FieldStore

    rig = REPO / "datasets" / "rigs" / "virtual-screen.yaml"
    run = {"name": "xvfb", "rig": {"kind": "devices", "config": os.path.relpath(rig, tmp_path)},
           "method": {"name": "brute-force", "settings": {"threshold": 0.0}},
           "output": {"field": "out/screen.r6d", "value_dtype": "float32"}}
    (tmp_path / "run.yaml").write_text(yaml.safe_dump(run))
    r = _cli_subprocess(["run.yaml", "--quiet"], tmp_path, tiny_xvfb)
    assert r.returncode == 0, r.stderr
    assert "1 position(s) captured" in r.stdout and "48 frames acquired" in r.stdout, r.stdout
    store = FieldStore.open(tmp_path / "out" / "screen.r6d")
    (t,) = store.read_position(0)
    assert t.projector_shape == (6, 8) and t.camera_shape == (6, 8)
    d = t.to_full().to_dense().reshape(48, 48)
    assert float(np.abs(d - np.eye(48)).max()) == 0.0  # projector pixel j lights camera pixel j with 1
    meta = store.capture_meta(0)["rig"]
    assert meta["rig"] == "virtual-screen" and meta["sync"]["stats"]["unchanged_accepted"] == 0
    assert meta["cameras"][0]["controls"]["exposure"]["state"] == "unsupported"

    # a screen grab has no exposure: an HDR bracket in the run is refused, nothing created
    run["hdr"] = {"exposures_s": [0.5, 1.0]}
    run["output"] = {"field": "out/hdr.r6d"}
    (tmp_path / "hdr.yaml").write_text(yaml.safe_dump(run))
    r = _cli_subprocess(["hdr.yaml", "--quiet"], tmp_path, tiny_xvfb)
    assert r.returncode == 2
    assert "run.hdr.exposures_s=[0.5, 1.0] replaces exposures_s=[1.0]" in r.stderr, r.stderr
    assert "cannot set its exposure" in r.stderr
    assert not (tmp_path / "out" / "hdr.r6d").exists()
