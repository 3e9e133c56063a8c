"""The allocator setting of the command line (:mod:`cobl.allocator`): a freed block of a few MB
is reused instead of paged in afresh. Each case runs in a fresh interpreter, since the setting
is process-wide and cannot be undone."""

from __future__ import annotations

import subprocess
import sys

import pytest

# 8 MB of ones allocated and freed 20 times; the minor page faults of the last 19
PROGRAM = """
import resource, sys
import numpy as np
from cobl.allocator import keep_freed_memory
took = keep_freed_memory() if sys.argv[1] == "keep" else None
np.ones(2**20)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(19):
    np.ones(2**20)
print(took, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", PROGRAM, mode], capture_output=True, text=True, check=True).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_freed_block_is_reused_instead_of_paged_in_again():
    took, kept = _faults("keep")
    if took != "True":
        pytest.skip("this C library takes no mallopt settings")
    _, default = _faults("default")
    if default < 19:
        pytest.skip(f"this allocator reuses freed blocks by default ({default} faults)")
    # glibc's default returns some of each freed block (500-odd faults here, 2026-12-25); kept,
    # fewer than one fault a block (0 here) where an 8 MB block paged in afresh is 2 048
    assert kept < 19


def test_the_command_line_keeps_freed_memory(monkeypatch):
    from cobl import cli

    calls = []
    monkeypatch.setattr(cli, "keep_freed_memory", lambda: calls.append(1) or True)
    assert cli.main(["--version"]) == 0
    assert calls == [1]
