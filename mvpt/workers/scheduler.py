"""Passes on a pool of Ray actors: dispatched by id, merged in id order, each once.

The driver's planner (:class:`Planner`) says which pass comes next; the
:class:`Scheduler` keeps every worker busy with up to ``depth`` passes (two
hide the round trip between a pass's end and the next one's start), hands
each result back in pass-id order (:class:`InOrder` keeps results that come
early until their turn), so that the merged sums, and the image, do not
depend on which worker finished first.  The results that are there together
are one batch, settled once (:meth:`Planner.settle`): the more workers, the
larger the batches, and the driver's fixed costs per batch (a checkpoint)
do not grow with their number.

Faults: a worker killed during a pass (its process gone: SIGKILL, the OOM
killer, its node lost) loses that pass and the ones queued behind it; Ray
restarts the actor (``max_restarts``) and the passes go to the next free
worker.  A pass is merged at most once whatever happens (its id is its
identity), and a pass that kills its worker MAX_ATTEMPTS times stops the
render with one line.  An error raised inside a pass is raised here.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from ..errors import MvptError

#: Tries of one pass whose worker dies under it before the render stops.
MAX_ATTEMPTS = 3


@dataclass(frozen=True)
class PassTask:
    """One pass as dispatched: its id, its native spp, and what else the pass
    needs from the driver (``payload``: e.g. the adaptive map)."""

    index: int
    spp: int
    payload: Any = None


class Planner(Protocol):
    """The driver's side: which pass next, and what to do with each result."""

    def next_task(self) -> PassTask | None:
        """The next pass to start, or None: none now (wait for results)."""

    def done(self) -> bool:
        """No pass will be asked for any more (the loop ends once none is in flight)."""

    def merge(self, task: PassTask, result: Any) -> None:
        """A pass's result, in pass-id order."""

    def settle(self) -> None:
        """After each batch of results (those that arrived together): the
        merged passes' aftermath, once (the renderer updated, a checkpoint)."""

    def remaining(self) -> int | None:
        """Passes still to start (None: not known, as in time mode)."""

    def halted(self) -> bool:
        """Stop now, the passes in flight abandoned (Ctrl-C, after a checkpoint)."""


class InOrder:
    """Results by pass id, released in id order from ``first`` on, each id once."""

    def __init__(self, first: int = 0):
        self.next = first
        self.waiting: dict[int, Any] = {}

    def add(self, index: int, result: Any) -> list[tuple[int, Any]]:
        """Keep ``result`` of pass ``index``; the results now due, in order.
        A second result for an id already released or waiting is dropped."""
        if index < self.next or index in self.waiting:
            return []
        self.waiting[index] = result
        due = []
        while self.next in self.waiting:
            due.append((self.next, self.waiting.pop(self.next)))
            self.next += 1
        return due


@dataclass
class Done:
    """What a worker's ``run(task)`` returns: its pid, the pass's seconds
    there, and the pass's result."""

    pid: int
    seconds: float
    result: Any


@dataclass
class Slot:
    """One worker: its actor handle and the passes in flight there."""

    index: int
    actor: Any
    pid: int | None = None
    in_flight: dict = field(default_factory=dict)  # ObjectRef -> (task, seconds sent)
    #: After its death: a call that returns once Ray has restarted it (no
    #: passes go there until then: they would fail while it restarts).
    probe: Any = None


@dataclass
class SchedulerStats:
    passes: int = 0
    #: Passes run again after their worker died, and the workers' deaths.
    passes_rerun: int = 0
    worker_deaths: int = 0
    #: Driver seconds fetching results (ray.get), merging them, and after
    #: each batch of results (Planner.settle: into the renderer, checkpoints).
    fetch_seconds: float = 0.0
    merge_seconds: float = 0.0
    settle_seconds: float = 0.0
    #: Seconds the workers spent in passes (as they measured them), summed.
    worker_seconds: float = 0.0
    #: Seconds from a pass's dispatch to its result at the driver, summed.
    round_trip_seconds: float = 0.0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class Scheduler:
    """Runs a planner's passes on ``actors`` (Ray actor handles with a
    ``run(task)`` method; ``replace(slot_index)`` builds a new actor where
    Ray will not restart the old one, ``revive(actor)`` readies a restarted
    or new one before passes go there).  ``notify`` gets one line per fault."""

    def __init__(
        self,
        actors: list,
        replace: Callable[[int], Any],
        depth: int = 2,
        notify: Callable[[str], None] | None = None,
        first: int = 0,
        revive: Callable[[Any], Any] | None = None,
    ):
        self.slots = [Slot(i, a) for i, a in enumerate(actors)]
        #: The call that readies a restarted (or replaced) worker; what it
        #: returns has the pid (an int, or a dict with "pid").
        self.revive = revive or (lambda actor: actor.pid.remote())
        self.replace = replace
        self.depth = depth
        self.notify = notify or (lambda line: None)
        self.order = InOrder(first)
        self.retry: deque[PassTask] = deque()
        self.attempts: dict[int, int] = {}
        self.stats = SchedulerStats()

    # -- the loop ---------------------------------------------------------------
    def run(self, planner: Planner) -> SchedulerStats:
        """Until the planner is done and every pass it started is merged."""
        import ray

        while True:
            self.fill(planner)
            refs = [ref for slot in self.slots for ref in slot.in_flight]
            probes = [slot.probe for slot in self.slots if slot.probe is not None]
            if not refs and planner.done() and not self.retry:
                return self.stats  # (workers still restarting are not waited for)
            if not refs and not probes:
                raise RuntimeError("the planner started no pass and is not done")
            waiting = refs + probes
            ready, rest = ray.wait(waiting, num_returns=1, timeout=1.0)
            if ready and rest:  # and every other result already there: one batch
                ready += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
            for ref in ready:
                probed = next((s for s in self.slots if s.probe == ref), None)
                if probed is not None:
                    self.probed(probed)
                elif any(ref in s.in_flight for s in self.slots):  # (not lost with its worker)
                    self.collect(ref, planner)
            t0 = time.perf_counter()
            planner.settle()
            self.stats.settle_seconds += time.perf_counter() - t0
            if planner.halted():
                return self.stats

    def fill(self, planner: Planner) -> None:
        """Give every worker passes up to ``depth``, one level at a time (so
        that consecutive ids go to different workers); queued ones only while
        more passes remain than workers (else a free worker waits while a
        busy one has a pass queued)."""
        for level in range(self.depth):
            for slot in self.slots:
                if len(slot.in_flight) > level or slot.probe is not None:
                    continue
                remaining = planner.remaining()
                if level > 0 and not self.retry and remaining is not None:
                    if remaining <= len(self.slots):
                        return
                task = self.retry.popleft() if self.retry else planner.next_task()
                if task is None:
                    return
                self.attempts[task.index] = self.attempts.get(task.index, 0) + 1
                ref = slot.actor.run.remote(task)
                slot.in_flight[ref] = (task, time.perf_counter())

    def collect(self, ref, planner: Planner) -> None:
        import ray
        from ray.exceptions import (
            ActorDiedError,
            ObjectLostError,
            OwnerDiedError,
            RayActorError,
            RayTaskError,
        )

        slot = next(s for s in self.slots if ref in s.in_flight)
        task, sent = slot.in_flight.pop(ref)
        t0 = time.perf_counter()
        try:
            done: Done = ray.get(ref)
        except RayTaskError as e:  # raised inside the pass: the render's error
            cause = e.cause if isinstance(e.cause, Exception) else None
            raise (cause or e) from None
        except (RayActorError, ObjectLostError, OwnerDiedError) as e:
            self.lost(slot, task, isinstance(e, ActorDiedError))
            return
        t1 = time.perf_counter()
        slot.pid = done.pid
        self.stats.fetch_seconds += t1 - t0
        self.stats.round_trip_seconds += t1 - sent
        self.stats.worker_seconds += done.seconds
        for _, (due_task, due) in self.order.add(task.index, (task, done)):
            planner.merge(due_task, due)
            self.stats.passes += 1
        self.stats.merge_seconds += time.perf_counter() - t1

    def lost(self, slot: Slot, task: PassTask, died: bool) -> None:
        """``task`` died with its worker, and with it every pass queued there:
        they run again first, on the next free workers.  A worker Ray will not
        restart (``died``: ActorDiedError) is replaced."""
        lost = [task] + [t for t, _ in slot.in_flight.values()]
        slot.in_flight.clear()
        for t in lost:
            if self.attempts[t.index] >= MAX_ATTEMPTS:
                raise MvptError(
                    f"pass {t.index} lost its worker {MAX_ATTEMPTS} times (out of memory? see"
                    " Ray's logs under /tmp/ray/session_latest/logs); render it with fewer"
                    " threads, a smaller wavefront_size or on bigger machines",
                    key="workers",
                )
        self.stats.worker_deaths += 1
        self.stats.passes_rerun += len(lost)
        pid = f" (pid {slot.pid})" if slot.pid else ""
        ids = ", ".join(str(t.index) for t in sorted(lost, key=lambda t: t.index))
        self.notify(f"worker {slot.index}{pid} died; running again: pass {ids}")
        self.retry = deque(sorted([*self.retry, *lost], key=lambda t: t.index))
        if died:
            slot.actor = self.replace(slot.index)
        slot.pid = None
        slot.probe = self.revive(slot.actor)

    def probed(self, slot: Slot) -> None:
        """The probe of a dead worker is back: alive again (its pid), still
        restarting (probe again, a little later), or not coming back (replaced)."""
        import ray
        from ray.exceptions import ActorDiedError, RayActorError

        try:
            back = ray.get(slot.probe)
            slot.pid, slot.probe = back["pid"] if isinstance(back, dict) else back, None
            return
        except ActorDiedError:
            slot.actor = self.replace(slot.index)
        except RayActorError:
            time.sleep(0.1)
        slot.probe = self.revive(slot.actor)
