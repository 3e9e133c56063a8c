"""A command that needs an optional extra which is not installed says so in one line."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

import cobl.extras
from cobl.cli import main
from cobl.extras import MissingExtraError, check_installed


@pytest.fixture
def without(monkeypatch):
    """Pretend the given modules are not installed."""
    missing: set[str] = set()
    real = importlib.util.find_spec
    monkeypatch.setattr(cobl.extras.importlib.util, "find_spec", lambda name, *a: None if name in missing else real(name, *a))
    return missing


@pytest.mark.parametrize(("argv", "module"), [
    (["--humans", "orca", "--planners", "vo"], "pyrvo"),
    (["--humans", "sf", "--planners", "vo"], "pysocialforce"),
    (["--humans", "sf", "--planners", "vo"], "numba"),
])
def test_simulate_asks_for_the_sim_extra(argv, module, without, tmp_path, capsys):
    without.add(module)
    rc = main(["simulate", "--scene", "circle", "--people", "1", "--episodes", "1", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "pip install 'cobl[sim]'" in err and module in err, err
    assert not (tmp_path / "o").exists()


def test_check_installed_names_the_extra(without):
    without.add("gymnasium")
    with pytest.raises(MissingExtraError, match=r"pip install 'cobl\[gym\]'"):
        check_installed("gymnasium")
    check_installed("pyrvo")  # installed: nothing happens


def test_the_core_planners_import_without_the_extras():
    """The planners and the planning commands never import the simulator's or the env's packages."""
    code = ("import sys; import cobl.cli, cobl.planners.registry as r; "
            "[r.make_planner(n) for n in ('straight', 'cbf-qp', 'vo', 'cobl', 'cobl-select')]; "
            "bad = [m for m in ('pyrvo', 'pysocialforce', 'numba', 'gymnasium') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
