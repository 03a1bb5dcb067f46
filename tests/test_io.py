"""crank_slider._io: atomic writes and output folders, in-process (test_signals runs processes)."""

from __future__ import annotations

import os
import signal

import pytest

from crank_slider._io import (
    MARKER_FILE,
    Interrupted,
    OutputError,
    OutputFolder,
    atomic_path,
    atomic_write_text,
    pending_signal,
    termination_as_interrupt,
)


def test_atomic_write_replaces_whole_and_cleans_up(tmp_path):
    target = tmp_path / "a.txt"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        assert tmp.parent == tmp_path and ".tmp" in tmp.name and tmp.suffix == ".txt"
        raise RuntimeError("disk full")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]
    # two temp names for one target never collide (unique names)
    with atomic_path(target) as t1, atomic_path(target) as t2:
        assert t1 != t2
        t1.write_text("one")
        t2.write_text("two")
    assert target.read_text() == "one"  # the outer block renamed last
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    assert (target.stat().st_mode & 0o777) == 0o644


def test_sigterm_inside_a_write_cleans_up(tmp_path):
    target = tmp_path / "b.txt"
    with pytest.raises(Interrupted) as info, atomic_path(target) as tmp:
        tmp.write_text("part")
        os.kill(os.getpid(), signal.SIGTERM)  # turned into Interrupted here
    assert info.value.signum == signal.SIGTERM
    assert list(tmp_path.iterdir()) == []
    # outside the block SIGTERM's handler is the default again
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
    with termination_as_interrupt():
        assert signal.getsignal(signal.SIGTERM) != signal.SIG_DFL
        # a new outermost scope does not report the signal of the earlier one
        assert pending_signal() is None


def test_output_folder_checks(tmp_path):
    with pytest.raises(OutputError, match="must name a folder"):
        OutputFolder("")
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match="is an existing file"):
        OutputFolder(tmp_path / "f")
    with pytest.raises(OutputError, match="parent folder"):
        OutputFolder(tmp_path / "f" / "sub")
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="use --force"):
        OutputFolder(other)
    with pytest.raises(OutputError, match="not a crank-slider output folder"):
        OutputFolder(other, force=True)
    assert (other / "notes.txt").read_text() == "mine"


def test_output_folder_commit_force_and_conflict(tmp_path):
    out = tmp_path / "out"
    a = OutputFolder(out)
    b = OutputFolder(out)  # a concurrent run: both checked while out did not exist
    for run, folder in (("a", a), ("b", b)):
        atomic_write_text(folder.file(MARKER_FILE), run)
        atomic_write_text(folder.file("data.csv"), run * 3)
    assert not out.exists()  # nothing visible before the commit
    a.commit()
    with pytest.raises(OutputError, match="another run wrote its results there meanwhile"):
        b.commit()
    assert (out / "data.csv").read_text() == "aaa"  # a's results, whole
    # --force replaces the folder whole: no file of the old run survives
    atomic_write_text(out / "extra.txt", "old run's")
    c = OutputFolder(out, force=True)
    atomic_write_text(c.file(MARKER_FILE), "c")
    c.commit()
    assert sorted(p.name for p in out.iterdir()) == [MARKER_FILE]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging or old folder


def test_output_folder_discarded_on_error(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt), OutputFolder(out) as folder:
        atomic_write_text(folder.file("x.csv"), "1")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_stale_staging_of_a_dead_process_removed(tmp_path):
    stale = tmp_path / ".out.staging-999999999-abc"
    stale.mkdir()
    (stale / "x.csv").write_text("from a SIGKILLed run")
    folder = OutputFolder(tmp_path / "out")
    assert not stale.exists()
    folder.discard()
