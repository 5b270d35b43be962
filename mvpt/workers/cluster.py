"""Ray for the workers: a local instance (``--workers N``) or an existing
cluster (``--ray-address``), started quietly and timed.

A local instance gets ``N * threads`` CPUs, no dashboard, a bounded object
store, and none of Ray's own lines on the user's terminal: the workers' output
stays in Ray's session logs (``log_to_driver=False``) and the raylet's notices
(a worker died, ...) are kept in :attr:`Cluster.notices` (the driver says what
it does about them, in one line of its own).  On a cluster the job ships this
copy of mvpt to the nodes (runtime environment ``py_modules``; Mitsuba,
Dr.Jit and Ray must be installed there, the same versions), and the scene's
folder travels through the object store (mvpt.workers.scene_files).
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import MvptError

#: Ray's smallest object store (ray_constants.OBJECT_STORE_MINIMUM_MEMORY_BYTES),
#: and the share of the machine's memory a local instance takes at most.
MIN_OBJECT_STORE = 128 << 20
MAX_OBJECT_STORE_SHARE = 0.25


@dataclass(frozen=True)
class Placement:
    """Where one worker runs: its Dr.Jit threads (the CPUs it reserves) and
    the node it is pinned to (None: where Ray places it)."""

    threads: int
    node: str | None = None


@dataclass
class Cluster:
    """Ray, started or joined for one render, and where its workers go."""

    placements: list[Placement]
    #: None: a local instance this render started (and stops).
    address: str | None
    #: Seconds of ray.init (starting a local instance, or joining the cluster).
    start_seconds: float
    #: Object store of a local instance, bytes (None on a cluster: its own).
    object_store_bytes: int | None = None
    #: The raylet's notices, kept off the terminal.
    notices: list[str] = field(default_factory=list)

    @property
    def local(self) -> bool:
        return self.address is None

    @property
    def workers(self) -> int:
        return len(self.placements)

    def stop(self) -> None:
        import ray

        if ray.is_initialized():
            ray.shutdown()

    def stats(self) -> dict:
        threads = sorted({p.threads for p in self.placements})
        return {
            "workers": self.workers,
            "threads_per_worker": threads[0] if len(threads) == 1 else threads,
            "ray_address": self.address or "local",
            "ray_start_seconds": self.start_seconds,
            **({"object_store_bytes": self.object_store_bytes} if self.local else {}),
        }


def local_threads(workers: int, threads: int | None) -> int:
    """Dr.Jit threads of each of ``workers`` local workers: ``threads`` if
    given, else the machine's cores shared out (at least 1)."""
    return threads or max(1, (os.cpu_count() or 1) // workers)


def object_store_bytes(pass_bytes: int, workers: int, scene_bytes: int = 0) -> int:
    """A local object store for ``workers`` results of ``pass_bytes`` in flight
    twice over (two passes queued per worker) and the scene's files, within
    [MIN_OBJECT_STORE, MAX_OBJECT_STORE_SHARE of the memory]."""
    want = 4 * workers * pass_bytes + 2 * scene_bytes
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return int(max(MIN_OBJECT_STORE, min(want, MAX_OBJECT_STORE_SHARE * memory)))


def cluster_placements(workers: int | None, threads: int | None, address: str) -> list[Placement]:
    """Workers on a joined cluster: ``workers`` of ``threads`` each (default:
    its CPUs shared out), Ray placing them; without ``workers``, one per alive
    node pinned there, with ``threads`` or all of the node's CPUs."""
    import ray

    nodes = [n for n in ray.nodes() if n.get("Alive") and n["Resources"].get("CPU", 0) >= 1]
    cpus = sum(int(n["Resources"]["CPU"]) for n in nodes)
    if workers is None:
        return [Placement(threads or int(n["Resources"]["CPU"]), n["NodeID"]) for n in nodes]
    threads = threads or max(1, cpus // workers)
    if workers * threads > cpus:
        raise MvptError(
            f"the cluster at {address} has {cpus} CPUs, fewer than {workers} workers"
            f" of {threads} threads; ask for fewer (--workers, --threads)",
            key="workers",
        )
    return [Placement(threads) for _ in range(workers)]


def start(
    workers: int | None,
    threads: int | None,
    address: str | None,
    pass_bytes: int = 0,
    scene_bytes: int = 0,
) -> Cluster:
    """Start a local Ray instance for ``workers`` workers, or join the cluster
    at ``address`` (see :func:`cluster_placements`).  Raises MvptError (one
    line) where Ray cannot start or the cluster cannot be reached."""
    import ray

    if ray.is_initialized():  # another render's (tests, notebooks): not ours to reuse
        ray.shutdown()
    notices: list[str] = []
    kwargs = dict(
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.WARNING,
        namespace="mvpt",
    )
    t0 = time.perf_counter()
    store = None
    try:
        if address is None:
            workers = workers or 1
            threads = local_threads(workers, threads)
            store = object_store_bytes(pass_bytes, workers, scene_bytes)
            ray.init(
                address="local", num_cpus=workers * threads, object_store_memory=store, **kwargs
            )
            placements = [Placement(threads) for _ in range(workers)]
        else:
            mvpt_dir = str(Path(__file__).resolve().parents[1])
            ray.init(address=address, runtime_env={"py_modules": [mvpt_dir]}, **kwargs)
            try:
                placements = cluster_placements(workers, threads, address)
            except MvptError:
                ray.shutdown()
                raise
    except MvptError:
        raise
    except (ConnectionError, RuntimeError, ValueError) as e:
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise MvptError(
            f"cannot start or reach {where}: {first}",
            key="ray_address" if address else "workers",
        ) from None
    _keep_notices(notices)
    return Cluster(placements, address, time.perf_counter() - t0, store, notices)


def _keep_notices(notices: list[str]) -> None:
    """Ray prints the raylet's notices (a worker died, its lease, its logs) on
    the driver's stdout; keep them in ``notices`` instead.  (Ray has no switch
    for it: its listener calls ray._private.worker.print_to_stdstream; where a
    later Ray renames it, its notices are printed as before.)"""
    from ray._private import worker

    printer = getattr(worker, "print_to_stdstream", None)
    if printer is None:
        return
    original = getattr(printer, "mvpt_original", printer)

    def kept(data, ignore_prefix):
        if data.get("pid") == "raylet":
            notices.extend(data.get("lines", []))
        else:
            original(data, ignore_prefix)

    kept.mvpt_original = original
    worker.print_to_stdstream = kept
