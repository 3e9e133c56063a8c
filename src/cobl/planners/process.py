"""A registry planner made and run in a process of its own.

A planner is Python between many small tensor operations, so a thread that plans shares the
interpreter lock with everything else in its process; beside a loop that reads messages and
writes commands (:class:`cobl.ros2.node.PlanningNode`), each waits on the other (the ROS 2
guide's latency section). :class:`ProcessPlanner` makes the planner
in a child process and forwards :meth:`plan` to it: the caller blocks (lock released) until the
child answers. The scenario goes over a socket pair, pickled, except its static geometry, which goes
once per map and is then referred to by a token. With ``workers=n`` there are ``n`` children,
and :meth:`ProcessPlanner.plan` may be called from ``n`` threads at once, each call made by a
child that is free (the one freed last: plans that do not overlap are all made by one child,
its caches warm): a plan asked for while another is in flight starts at once instead of waiting
for it.

    planner = ProcessPlanner("cobl")
    plan = planner.plan(scenario, 1, seed=0)   # made in the child
    planner.close()
"""

from __future__ import annotations

import io
import pickle
import queue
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
        self.name = name
        self.lock = threading.Lock()
        self.static = None  # the static geometry the child holds

    def wait_ready(self) -> dict:
        """Waits for the child's planner to be made; returns its :func:`_attributes`."""
        if not self.conn.poll(_START_TIMEOUT_S):
            self.close()
            raise ConfigError(f"planner {self.name!r}: its process did not start in {_START_TIMEOUT_S:g} s")
        return self._answer()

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


class _Pool:
    """``workers`` children of one planner, started at once, and which of them are free."""

    def __init__(self, name: str, options: dict, workers: int) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"planner workers: expected a positive integer, got {workers!r}")
        self.children: list[_Child] = []
        try:
            for _ in range(workers):
                self.children.append(_Child(name, options))
            answers = [child.wait_ready() for child in self.children]
        except BaseException:
            self.close()
            raise
        self.attributes = {0: answers[0]}  # planner key -> _attributes (the same in every child)
        # last freed, first taken: one child makes every plan that does not overlap another, its
        # caches warm; the others only take the overlaps
        self.free: queue.LifoQueue[_Child] = queue.LifoQueue()
        for child in reversed(self.children):
            self.free.put(child)

    def plan(self, key: int, args: tuple, kwargs: dict):
        child = self.free.get()  # blocks while every child plans
        try:
            return child.plan(key, args, kwargs)
        finally:
            self.free.put(child)

    def variant(self, key: int, changes: dict) -> int:
        """The variant ``changes`` of planner ``key``, made in every child; its key."""
        answers = [child.ask("variant", key, changes) for child in self.children]
        new_key, attributes = answers[0]
        assert all(a[0] == new_key for a in answers), "children disagree on the variant's key"
        self.attributes[new_key] = attributes
        return new_key

    def close(self) -> None:
        for child in self.children:
            child.close()


class ProcessPlanner:
    """The registry planner ``name`` (with ``options``) in ``workers`` child processes (module
    docstring).

    Attributes ``name``, ``refine`` and ``robots`` are the child planner's; :meth:`variant`
    makes a variant in the same children. :class:`ConfigError` or the child's own exception when
    it cannot be made; an exception raised by a plan in a child is raised by :meth:`plan`."""

    def __init__(self, name: str, workers: int = 1, _pool: _Pool | None = None, _key: int = 0, **options) -> None:
        self._pool = _pool if _pool is not None else _Pool(name, options, workers)
        self._key = _key
        self.workers = len(self._pool.children)
        attributes = self._pool.attributes[_key]
        self.name = attributes["name"] or name
        self.refine = attributes["refine"]
        self.robots = attributes["robots"]
        self._registry_name = name
        if not attributes["has_variant"]:
            self.variant = None  # as a planner without variants

    def plan(self, scenario, n_samples: int = 1, seed: int = 0, previous_plan=None):
        """The child planner's ``plan(scenario, n_samples, seed, previous_plan=...)`` (the last
        dropped where it takes none), made by a free child (waits while all of them plan)."""
        return self._pool.plan(self._key, (scenario, n_samples, seed), {"previous_plan": previous_plan})

    def warm_up(self, scenario, n_samples: int = 1) -> None:
        """One plan of ``scenario`` in every child (loading and tracing the network there)."""
        for child in self._pool.children:
            child.plan(self._key, (scenario, n_samples, 0), {"previous_plan": None})

    def variant(self, **changes) -> "ProcessPlanner":
        """The child planner's ``variant(**changes)``, made in the same children."""
        return ProcessPlanner(self._registry_name, _pool=self._pool, _key=self._pool.variant(self._key, changes))

    def close(self) -> None:
        """Ends the child processes (every variant's too)."""
        self._pool.close()
