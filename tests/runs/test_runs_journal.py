"""The capture journal: durable append, exact replay, torn tails cut, bounded size."""

import numpy as np
import pytest

from capture.journal import Journal, JournalSettings, pattern_digest
from reflectance6d.errors import JournalError


def _frames(rng, shapes=((5, 6, 1), (4, 3, 1))):
    return [rng.normal(size=s).astype(np.float32) for s in shapes]


def _write(tmp_path, n=12, settings=None, seed=0):
    rng = np.random.default_rng(seed)
    j = Journal.open(tmp_path / "j", "digest-a", settings or JournalSettings(fsync=False))
    pj = j.position(3)
    pj.write_start({"reading": [0.1, 0.2, 0.3], "settings": {"threshold": 0.5}})
    written = []
    for k in range(n):
        f = _frames(rng)
        obs = pj.append_frames(k, pattern_digest(np.full((4, 4), k / n)), f, 0.01 * k)
        written.append(obs)
    pj.close()
    return j, pj.path, written


def test_replay_is_exact_and_ordered(tmp_path):
    j, path, written = _write(tmp_path)
    again = Journal.open(tmp_path / "j", "digest-a").position(3)
    assert again.start["reading"] == [0.1, 0.2, 0.3] and again.start["settings"] == {"threshold": 0.5}
    assert again.n_frames == 12
    entries = list(again.replay())
    assert [e.index for e in entries] == list(range(12))
    for e, w in zip(entries, written):
        assert e.pattern_digest == pattern_digest(np.full((4, 4), e.index / 12))
        for a, b in zip(e.frames, w):
            assert a.dtype == np.float32
            np.testing.assert_array_equal(a, b)
    assert entries[5].acquire_s == pytest.approx(0.05)


def test_torn_tail_is_cut_wherever_the_last_record_breaks(tmp_path):
    j, path, written = _write(tmp_path, n=4)
    full = path.read_bytes()
    # the offset where the last record starts: the file of 3 frames
    j3, path3, _ = _write(tmp_path / "three", n=3)
    start_last = len(path3.read_bytes())
    assert 0 < start_last < len(full)
    # every byte of the record's fixed head and JSON header, then a stride through the payload
    head = list(range(start_last, min(start_last + 160, len(full))))
    cuts = head + list(range(head[-1] + 1, len(full), 17)) + [len(full) - 1]
    for cut in cuts:
        path.write_bytes(full[:cut])
        pj = Journal.open(tmp_path / "j", "digest-a").position(3)
        assert pj.n_frames == 3, cut
        assert path.stat().st_size == start_last  # torn bytes removed from the file
        got = list(pj.replay())
        for e, w in zip(got, written[:3]):
            np.testing.assert_array_equal(e.frames[0], w[0])
    assert j.stats.torn_bytes_cut == 0
    # after a cut the journal continues: appending frame 3 again gives 4 frames
    path.write_bytes(full[:start_last + 7])
    pj = Journal.open(tmp_path / "j", "digest-a").position(3)
    pj.append_frames(3, "x", written[3], 0.0)
    pj.close()
    assert Journal.open(tmp_path / "j", "digest-a").position(3).n_frames == 4


def test_garbage_after_the_records_is_cut_and_a_start_only_file_survives(tmp_path):
    j, path, _ = _write(tmp_path, n=2)
    size = path.stat().st_size
    with open(path, "ab") as f:
        f.write(np.random.default_rng(1).bytes(100))
    pj = Journal.open(tmp_path / "j", "digest-a").position(3)
    assert pj.n_frames == 2 and path.stat().st_size == size
    assert pj.journal.stats.torn_bytes_cut == 100
    # a position file cut inside its start record is removed: the position starts afresh
    path.write_bytes(path.read_bytes()[:10])
    pj = Journal.open(tmp_path / "j", "digest-a").position(3)
    assert pj.start is None and not path.exists()


def test_size_limit_refuses_the_append_that_would_exceed_it(tmp_path):
    rng = np.random.default_rng(2)
    settings = JournalSettings(fsync=False, max_bytes=4000, compress_level=0)
    j = Journal.open(tmp_path / "j", "d", settings)
    pj = j.position(0)
    pj.write_start({})
    n = 0
    with pytest.raises(JournalError, match="beyond journal.max_bytes=4000"):
        for k in range(100):
            pj.append_frames(k, "p", _frames(rng), 0.0)
            n += 1
    pj.close()
    assert 0 < n < 100
    assert j.nbytes() <= 4000
    assert j.report()["peak_bytes"] <= 4000
    assert Journal.open(tmp_path / "j", "d").position(0).n_frames == n  # what was written stays replayable


def test_another_runs_journal_is_refused(tmp_path):
    _write(tmp_path)
    with pytest.raises(JournalError, match="belongs to another run configuration"):
        Journal.open(tmp_path / "j", "digest-b")


def test_float16_frames_are_what_the_planner_observes(tmp_path):
    rng = np.random.default_rng(3)
    j = Journal.open(tmp_path / "j", "d", JournalSettings(fsync=False, frame_dtype="float16"))
    pj = j.position(1)
    pj.write_start({})
    f = _frames(rng)
    observed = pj.append_frames(0, "p", f, 0.0)
    pj.close()
    for o, a in zip(observed, f):
        np.testing.assert_array_equal(o, a.astype(np.float16).astype(np.float32))
        assert np.max(np.abs(o - a)) <= 1e-3 * np.max(np.abs(a))  # float16: ~3 significant digits
    (e,) = Journal.open(tmp_path / "j", "d").position(1).replay()
    for o, r in zip(observed, e.frames):
        np.testing.assert_array_equal(o, r)
