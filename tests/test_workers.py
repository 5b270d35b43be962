"""Passes on Ray workers (mvpt.workers): one Ray instance of two local workers
shared by the module's tests (starting one costs seconds on two cores)."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import pytest

from mvpt.workers import cluster
from mvpt.workers.scheduler import Done, InOrder, PassTask, Scheduler

ray = pytest.importorskip("ray")
# The stand-in workers below travel by value (the workers cannot import this file).
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def ray_cluster():
    c = cluster.start(workers=2, threads=1, address=None)
    yield c
    c.stop()


def test_in_order_releases_each_id_once_in_order():
    order = InOrder(first=3)
    assert order.add(4, "b") == []
    assert order.add(3, "a") == [(3, "a"), (4, "b")]
    assert order.add(4, "again") == []  # merged already: dropped
    assert order.add(6, "d") == []
    assert order.add(6, "twice") == []  # waiting already: dropped
    assert order.add(5, "c") == [(5, "c"), (6, "d")]
    assert order.next == 7 and not order.waiting


class StandIn:
    """A pass that takes ``seconds`` and returns its id squared."""

    def __init__(self, seconds: float):
        self.seconds = seconds

    def pid(self) -> int:
        return os.getpid()

    def run(self, task: PassTask) -> Done:
        time.sleep(self.seconds)
        return Done(os.getpid(), self.seconds, task.index**2)


class Planned:
    """n passes known up front."""

    def __init__(self, n: int):
        self.n, self.started, self.merged = n, 0, []

    def next_task(self):
        if self.started == self.n:
            return None
        self.started += 1
        return PassTask(self.started - 1, 1)

    def done(self) -> bool:
        return self.started == self.n

    def merge(self, task, done):
        self.merged.append((task.index, done.result))


def test_killed_worker_loses_only_its_passes(ray_cluster):
    remote = ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=0)(StandIn)
    actors = [remote.remote(0.2) for _ in range(2)]
    victim = ray.get(actors[0].pid.remote())
    ray.get(actors[1].pid.remote())
    lines = []
    scheduler = Scheduler(actors, lambda i: remote.remote(0.2), depth=2, notify=lines.append)
    planner = Planned(10)
    # Worker 0 is in its second pass at 0.3 s.
    threading.Timer(0.3, os.kill, (victim, signal.SIGKILL)).start()
    stats = scheduler.run(planner)
    assert planner.merged == [(i, i * i) for i in range(10)]
    assert stats.passes == 10 and stats.worker_deaths == 1
    assert 1 <= stats.passes_rerun <= 2  # the pass it ran and the one queued there
    assert len(lines) == 1 and f"worker 0 (pid {victim}) died" in lines[0]
    assert ray.get(actors[0].pid.remote()) != victim  # restarted by Ray
