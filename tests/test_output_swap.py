"""The output layer's promise, tested by breaking it at every step: a kill (SIGKILL in a forked
child) or an exception before each file-system call of a staged write leaves ``--out`` holding
the complete old output or the complete new one, and the next opening cleans up."""

from __future__ import annotations

import errno
import json
import os
import signal

import pytest

import cobl.output as output
from cobl.errors import OutputError
from cobl.output import MARKER, staged_output

# The os functions the layer changes the file system with (each call is one step).
STEPS = ("mkdir", "rename", "replace", "unlink", "rmdir", "chmod", "open", "ftruncate", "write", "fsync")


def _write(out, content: str) -> None:
    with staged_output(out, "test") as staging:
        for name in ("a.txt", "b.txt"):
            (staging / name).write_text(content)


def _state(out) -> str | None:
    """``"old"`` / ``"new"`` when ``out`` holds exactly that complete output, else ``None``."""
    if not out.is_dir():
        return None
    names = sorted(p.name for p in out.iterdir())
    if names != sorted([MARKER, "a.txt", "b.txt"]):
        return None
    texts = {(out / n).read_text() for n in ("a.txt", "b.txt")}
    marker = json.loads((out / MARKER).read_text())
    return texts.pop() if len(texts) == 1 and marker["complete"] else None


class _Counter:
    """Wraps the :data:`STEPS` of ``os``; ``on_step(k)`` runs before step ``k``."""

    def __init__(self, monkeypatch, on_step=None) -> None:
        self.count = 0
        for name in STEPS:
            real = getattr(os, name)
            monkeypatch.setattr(os, name, self._wrap(real, on_step))

    def _wrap(self, real, on_step):
        def step(*args, **kwargs):
            self.count += 1
            if on_step is not None:
                on_step(self.count - 1)
            return real(*args, **kwargs)
        return step


def _steps_of_a_write(tmp_path, monkeypatch) -> int:
    out = tmp_path / "probe"
    _write(out, "old")
    with monkeypatch.context() as patch:
        counter = _Counter(patch)
        _write(out, "new")
    return counter.count


def _leftovers(tmp_path, name: str = "out") -> list[str]:
    return sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(f".{name}"))


@pytest.fixture(params=["exchange", "two renames"])
def swap(request, monkeypatch):
    if request.param == "two renames":
        monkeypatch.setattr(output, "_exchange", lambda a, b: False)
    return request.param


def test_a_kill_before_any_step_leaves_old_or_new_and_a_rerun_cleans_up(tmp_path, monkeypatch, swap):
    total = _steps_of_a_write(tmp_path, monkeypatch)
    assert total > 10
    outcomes = set()
    for k in range(total + 1):
        out = tmp_path / f"run{k}" / "out"
        _write(out, "old")
        pid = os.fork()
        if pid == 0:  # the child writes "new" and is killed before step k
            try:
                def kill(i, k=k):
                    if i == k:
                        os.kill(os.getpid(), signal.SIGKILL)
                _Counter(monkeypatch, kill)
                _write(out, "new")
            finally:
                os._exit(0)
        _, status = os.waitpid(pid, 0)
        killed = os.WIFSIGNALED(status)
        state = _state(out)
        if swap == "two renames" and state is None:
            # killed between the two renames: the next opening restores the old output
            with monkeypatch.context() as patch:
                patch.setattr(output, "_exchange", lambda a, b: False)
                output._Opened(out, "--out").lock.release()
            state = _state(out)
        assert state in ("old", "new"), (k, sorted(p.name for p in out.parent.iterdir()))
        assert state == "new" or killed
        outcomes.add(state)
        _write(out, "third")  # the rerun
        assert _state(out) == "third"
        assert _leftovers(out.parent) == [], k
    assert outcomes == {"old", "new"}


def test_an_exception_at_any_step_leaves_old_or_new_and_a_rerun_cleans_up(tmp_path, monkeypatch, swap):
    total = _steps_of_a_write(tmp_path, monkeypatch)
    for k in range(total):
        out = tmp_path / f"run{k}" / "out"
        _write(out, "old")

        def fail(i, k=k):
            if i == k:
                raise OSError(errno.EIO, "injected failure")
        with monkeypatch.context() as patch:
            _Counter(patch, fail)
            try:
                _write(out, "new")
            except OSError:
                pass
        assert _state(out) in ("old", "new"), (k, sorted(p.name for p in out.parent.iterdir()))
        _write(out, "third")
        assert _state(out) == "third" and _leftovers(out.parent) == [], k


def test_a_second_writer_of_the_same_folder_fails_at_once(tmp_path):
    out = tmp_path / "out"
    with staged_output(out, "test") as staging:
        (staging / "a.txt").write_text("first")
        with pytest.raises(OutputError, match=rf"another cobl process \(pid {os.getpid()}\) is writing it"):
            with staged_output(out, "test"):
                raise AssertionError("the second writer must not start")
    assert (out / "a.txt").read_text() == "first" and _leftovers(tmp_path) == []


def test_recovery_deletes_only_folders_it_wrote(tmp_path):
    out = tmp_path / "out"
    _write(out, "old")
    foreign = tmp_path / ".out.tmp-abcdefgh"  # a name the layer could have made, but not marked
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("keep")
    other = tmp_path / ".out.tmp-x.tmp-abcdefgh"  # staged for a folder named "out.tmp-x"
    other.mkdir()
    (other / MARKER).write_text("{}")
    ours = tmp_path / ".out.tmp-12345678"
    ours.mkdir()
    (ours / MARKER).write_text("{}")
    (ours / "half.npz").write_text("partial")
    _write(out, "new")
    assert (foreign / "thesis.tex").read_text() == "keep" and other.is_dir() and not ours.exists()
    assert _state(out) == "new"


def test_umask_decides_permissions(tmp_path):
    previous = os.umask(0o027)
    try:
        _write(tmp_path / "out", "x")
    finally:
        os.umask(previous)
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o750
    assert (tmp_path / "out" / "a.txt").stat().st_mode & 0o777 == 0o640
    assert (tmp_path / "out" / MARKER).stat().st_mode & 0o777 == 0o640
