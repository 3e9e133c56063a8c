"""A registry planner made and run in a process of its own.

A planner is Python between many small tensor operations, so a thread that plans shares the
interpreter lock with everything else in its process; beside a loop that reads messages and
writes commands (:class:`cobl.ros2.node.PlanningNode`), each waits on the other (the ROS 2
guide's latency section). :class:`ProcessPlanner` makes the planner
in a child process and forwards :meth:`plan` to it: the caller blocks (lock released) until the
child answers. The scenario goes over a socket pair, pickled, except its static geometry, which goes
once per map and is then referred to by a token.

    planner = ProcessPlanner("cobl")
    plan = planner.plan(scenario, 1, seed=0)   # made in the child
    planner.close()
"""

from __future__ import annotations

import io
import pickle
import socket
import subprocess
import sys
import threading
from multiprocessing.connection import Connection

from cobl.errors import ConfigError

_START_TIMEOUT_S = 300.0  # s, to import torch and load a checkpoint in the child


class _Pickler(pickle.Pickler):
    """Pickles ``static`` as a reference (:meth:`persistent_id`)."""

    def __init__(self, file, static) -> None:
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self.static = static

    def persistent_id(self, obj):
        return "static" if obj is not None and obj is self.static else None


class _Unpickler(pickle.Unpickler):
    def __init__(self, file, static) -> None:
        super().__init__(file)
        self.static = static

    def persistent_load(self, token):
        return self.static


def _main(fd: int) -> None:
    """The child's entry point: serve on the connection of file descriptor ``fd``."""
    conn = Connection(fd)
    _serve(conn, *conn.recv())


def _serve(conn, name: str, options: dict) -> None:
    """The child: make the planner, then answer requests until the pipe closes. Requests:
    ``("static", geometry)``; ``("variant", key, changes)`` -> a new key; ``("plan", key, bytes)``
    -> a Plan. Every answer is ``(ok, value)``, an exception when not ok."""
    from cobl.planners.registry import make_planner
    from cobl.sim.controllers import accepts_previous_plan

    try:
        planners = {0: make_planner(name, **options)}
    except BaseException as err:  # noqa: BLE001 - the parent re-raises it
        conn.send((False, err))
        return
    conn.send((True, _attributes(planners[0])))
    static = None
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        try:
            if request[0] == "static":
                static = request[1]
                answer = None
            elif request[0] == "variant":
                key = max(planners) + 1
                planners[key] = planners[request[1]].variant(**request[2])
                answer = (key, _attributes(planners[key]))
            else:
                planner = planners[request[1]]
                args, kwargs = _Unpickler(io.BytesIO(request[2]), static).load()
                if not accepts_previous_plan(planner):
                    kwargs.pop("previous_plan", None)
                answer = planner.plan(*args, **kwargs)
            conn.send((True, answer))
        except BaseException as err:  # noqa: BLE001 - a failed plan is the parent's to handle
            try:
                conn.send((False, err))
            except Exception:  # an exception that does not pickle
                conn.send((False, RuntimeError(f"{type(err).__name__}: {err}")))


def _attributes(planner) -> dict:
    """What callers read off a planner besides :meth:`plan`."""
    return {"name": getattr(planner, "name", None), "refine": getattr(planner, "refine", "never"),
            "robots": tuple(getattr(planner, "robots", ("single-integrator",))),
            "has_variant": callable(getattr(planner, "variant", None))}


class _Child:
    """The child process and its pipe, shared by a planner and its variants."""

    def __init__(self, name: str, options: dict) -> None:
        # a fresh interpreter (no fork of a process with threads and torch; no re-import of the
        # caller's __main__ as multiprocessing's spawn does), talking over a socket pair
        ours, theirs = socket.socketpair()
        self.process = subprocess.Popen([sys.executable, "-c", f"from cobl.planners.process import _main; _main({theirs.fileno()})"],
                                        pass_fds=(theirs.fileno(),))
        theirs.close()
        self.conn = Connection(ours.detach())
        self.conn.send((name, options))
        self.lock = threading.Lock()
        self.static = None  # the static geometry the child holds
        if not self.conn.poll(_START_TIMEOUT_S):
            self.close()
            raise ConfigError(f"planner {name!r}: its process did not start in {_START_TIMEOUT_S:g} s")
        self.attributes = {0: self._answer()}  # planner key -> _attributes

    def _answer(self):
        try:
            ok, value = self.conn.recv()
        except EOFError:
            raise RuntimeError(f"the planner process ended (exit code {self.process.poll()})") from None
        if not ok:
            raise value
        return value

    def ask(self, *request):
        with self.lock:
            self.conn.send(request)
            return self._answer()

    def plan(self, key: int, args: tuple, kwargs: dict):
        scenario = args[0]
        static = getattr(scenario, "static", None)
        with self.lock:
            if static is not None and static is not self.static:
                self.conn.send(("static", static))
                self._answer()
                self.static = static
            buffer = io.BytesIO()
            _Pickler(buffer, self.static).dump((args, kwargs))
            self.conn.send(("plan", key, buffer.getvalue()))
            return self._answer()

    def close(self) -> None:
        self.conn.close()  # the child's recv ends: it returns
        try:
            self.process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.process.kill()


class ProcessPlanner:
    """The registry planner ``name`` (with ``options``) in a child process (module docstring).

    Attributes ``name``, ``refine`` and ``robots`` are the child planner's; :meth:`variant`
    makes a variant in the same child. :class:`ConfigError` or the child's own exception when
    it cannot be made; an exception raised by a plan in the child is raised by :meth:`plan`."""

    def __init__(self, name: str, _child: _Child | None = None, _key: int = 0, **options) -> None:
        self._child = _child if _child is not None else _Child(name, options)
        self._key = _key
        attributes = self._child.attributes[_key]
        self.name = attributes["name"] or name
        self.refine = attributes["refine"]
        self.robots = attributes["robots"]
        self._registry_name = name
        if not attributes["has_variant"]:
            self.variant = None  # as a planner without variants

    def plan(self, scenario, n_samples: int = 1, seed: int = 0, previous_plan=None):
        """The child planner's ``plan(scenario, n_samples, seed, previous_plan=...)`` (the last
        dropped where it takes none)."""
        return self._child.plan(self._key, (scenario, n_samples, seed), {"previous_plan": previous_plan})

    def variant(self, **changes) -> "ProcessPlanner":
        """The child planner's ``variant(**changes)``, made in the same child."""
        key, attributes = self._child.ask("variant", self._key, changes)
        self._child.attributes[key] = attributes
        return ProcessPlanner(self._registry_name, _child=self._child, _key=key)

    def close(self) -> None:
        """Ends the child process (every variant's too)."""
        self._child.close()
