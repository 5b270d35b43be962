"""The driver of a render on Ray workers (``--workers N``, ``--ray-address``).

The driver holds the render's own Renderer: its schedule says which passes
to run (spp mode: the plan, known up front; time mode: passes sized to the
time left until the budget is spent), the workers render them
(mvpt.workers.worker), and their sums are merged into the driver's renderer
in pass-id order (mvpt.workers.scheduler): the same images as one process
with the same passes, to float tolerance.  The driver writes the
checkpoints (``on_merged``), shows the one progress bar and finishes the
images (mvpt.integrators.renderer: AOVs, side estimators, stats).

Adaptive renders: the two pilots run at once, then one pass at a time: a
pass's sample map comes from the merged half films of every pass before it,
so the driver computes it (and its half's film-sequence counters) once the
pass before is merged, and ships them with the pass (:class:`Adaptive`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from ..adaptive import PILOT_PASSES
from ..errors import MvptError
from ..progress import progress_bar
from . import cluster as ray_cluster
from .scene_files import pack
from .scheduler import Done, PassTask, Scheduler
from .transit import MapPayload
from .worker import PassWorker, WorkerJob

#: spp mode without pass_spp: passes per worker (the last round's idle share
#: is at most 1 / PASSES_PER_WORKER of the render).
PASSES_PER_WORKER = 4


@dataclass(frozen=True)
class Workers:
    """Where a job's passes run: ``workers`` processes (None: one per node on a
    cluster), a cluster's ``address`` (None: a local Ray instance), and what
    the workers need besides the renderer's observers and settings."""

    workers: int | None
    address: str | None
    scene: str
    params: dict
    animation: Any = None
    #: Folders left out of the scene's folder shipped to a cluster (the output).
    leave_out: tuple[str, ...] = ()
    #: The scene importer's options (mvpt.scene.loader.ImportOptions; its
    #: environment map travels with the scene).
    options: Any = None

    @staticmethod
    def of_job(job) -> Workers | None:
        """The job's workers (None: render in this process); the job file's
        animation, if any (else the workers' scene's own)."""
        if job.workers is None and job.ray_address is None:
            return None
        from ..scene.loader import ImportOptions

        options = ImportOptions(job.animation_name, job.envmap)
        return Workers(
            job.workers, job.ray_address, job.scene, dict(job.params), job.animation,
            (job.out_dir,), options,
        )  # fmt: skip


def default_pass_spp(settings, workers: int):
    """Settings whose spp-mode passes give every worker PASSES_PER_WORKER of
    them (settings.pass_spp where given; time mode and adaptive renders size
    their own passes)."""
    timed_or_given = settings.time is not None or settings.pass_spp is not None
    if timed_or_given or settings.adaptive or workers < 2:  # (adaptive: passes of its own)
        return settings
    return replace(settings, pass_spp=max(1, -(-settings.spp // (PASSES_PER_WORKER * workers))))


class Planned:
    """spp mode: the schedule's passes, known up front; each given the spp of
    the ones before it (where its film points start)."""

    def __init__(self, renderer, bar):
        self.renderer, self.bar = renderer, bar
        schedule = renderer.schedule
        self.plan = [schedule.pass_spp(i) for i in range(schedule.passes_wanted)]
        self.started = len(renderer.records)  # resumed: those are merged in

    def next_task(self) -> PassTask | None:
        if self.started >= len(self.plan):
            return None
        k = self.started
        self.started += 1
        return PassTask(k, self.plan[k], self.plan[:k])

    def done(self) -> bool:
        return self.started >= len(self.plan)

    def remaining(self) -> int:
        return len(self.plan) - self.started

    def progress(self) -> tuple[float, float]:
        return len(self.renderer.records), len(self.plan)


class Timed:
    """Time mode: passes as the schedule sizes them (two small ones, then
    growing, mvpt.integrators.schedule) until the budget is spent, each cut
    to the time left at its dispatch."""

    def __init__(self, renderer, bar):
        self.renderer, self.bar = renderer, bar
        self.budget = renderer.settings.time
        self.sizes = [r.spp for r in renderer.records]
        self.start = time.perf_counter() - renderer.seconds
        self.stopped = False

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def next_task(self) -> PassTask | None:
        if self.stopped:
            return None
        r = self.renderer
        left = self.budget - self.elapsed()
        spp = r.next_spp(left) if r.records else (r.schedule.pass_spp(0) if left > 0 else 0)
        if spp <= 0:
            self.stopped = True
            return None
        k = len(self.sizes)
        self.sizes.append(spp)
        return PassTask(k, spp, self.sizes[:k])

    def done(self) -> bool:
        return self.stopped

    def remaining(self) -> None:
        return None

    def progress(self) -> tuple[float, float]:
        return min(self.elapsed(), self.budget), self.budget


class Adaptive(Timed):
    """Adaptive renders: the passes of one process (mvpt.integrators.renderer:
    spp mode's count, time mode's budget, the target error).  The two pilots
    are dispatched at once (time mode: the second while time is left, before
    the first's cost is known); pass k >= 2 once passes 0 .. k - 1 are merged,
    with the sample map and counters of the merged halves (a MapPayload): the
    map of pass k depends on pass k - 1's result, so one pass is in flight.
    The clock and the stop are Timed's (``budget`` None in spp mode)."""

    def next_task(self) -> PassTask | None:
        r, k = self.renderer, len(self.sizes)
        if self.stopped:
            return None
        left = None if self.budget is None else self.budget - self.elapsed()
        payload = self.sizes[:k]
        if k < PILOT_PASSES:
            go = k < r.schedule.passes_wanted if left is None else left > 0
            spp = r.schedule.pass_spp(k) if go else 0
        elif len(r.records) < k:
            return None  # (its map needs pass k - 1 merged)
        else:
            spp = r.next_spp(left or 0.0)
            if spp > 0:
                payload = MapPayload.of(payload, r.adaptive_map(k))
        if spp <= 0:
            self.stopped = True
            return None
        self.sizes.append(spp)
        return PassTask(k, spp, payload)

    def remaining(self) -> int | None:
        if self.budget is not None:
            return None
        return max(0, self.renderer.schedule.passes_wanted - len(self.sizes))

    def progress(self) -> tuple[float, float]:
        if self.budget is not None:
            return super().progress()
        return len(self.renderer.records), self.renderer.schedule.passes_wanted


class Merging:
    """A planner's passes merged in pass order, a batch at a time: the passes
    that arrive together are summed host-side (PassSums.merged) and added to
    the driver's renderer once (Renderer.add_sums: the slower of the two);
    then time mode's next pass size, the renderer's seconds (the wall time of
    the pass loop: what a budget counts, and a checkpoint keeps), the
    progress bar, ``on_merged()`` and the checkpoints' ``driver.after_pass``
    (mvpt.checkpoint: a checkpoint when due; True stops the render there).
    Once Ctrl-C is asked, no pass is started."""

    def __init__(self, planner, renderer, bar, task, driver=None, on_merged=None):
        self.planner, self.renderer = planner, renderer
        self.bar, self.task, self.driver, self.on_merged = bar, task, driver, on_merged
        #: Bytes of the passes' results as received, and of their PassSums.
        self.received_bytes = self.sums_bytes = 0
        self.worker_compile_seconds = self.add_seconds = self.checkpoint_seconds = 0.0
        self.start = time.perf_counter() - renderer.seconds
        self.batch = None
        self.batches = 0
        self.stopped = False

    def stopping(self) -> bool:
        return self.stopped or bool(getattr(self.driver, "stop_requested", False))

    def next_task(self):
        return None if self.stopping() else self.planner.next_task()

    def done(self) -> bool:
        return self.stopping() or self.planner.done()

    def halted(self) -> bool:
        return self.stopped

    def remaining(self):
        return self.planner.remaining()

    def merge(self, task: PassTask, done: Done) -> None:
        sums = done.result.unpacked()
        self.received_bytes += done.result.nbytes
        self.sums_bytes += sums.nbytes
        self.worker_compile_seconds += sums.counters.get("compile_seconds", 0.0)
        self.batch = sums if self.batch is None else self.batch.merged(sums)

    def settle(self) -> None:
        if self.batch is None:
            return
        r = self.renderer
        t0 = time.perf_counter()
        r.add_sums(self.batch)
        self.batch = None
        self.batches += 1
        error = r.measure_error()  # (adaptive: as one process does after each pass)
        self.add_seconds += time.perf_counter() - t0
        r.seconds = time.perf_counter() - self.start
        r.schedule.grow(len(r.records), r.pass_cost())
        if self.bar is not None:
            completed, total = self.planner.progress()
            self.bar.update(self.task, completed=completed, total=total,
                            description=r.progress_text(error))  # fmt: skip
        if self.on_merged is not None:
            self.on_merged()
        if self.driver is not None:
            t0 = time.perf_counter()
            self.stopped = bool(self.driver.after_pass(r))
            self.checkpoint_seconds += time.perf_counter() - t0


class Pool:
    """Ray and the workers of one render: started on entering (the workers
    load the scene while the driver builds its own renderer), stopped on
    leaving.  ``workers``: how many there are (spp mode sizes its passes by
    it, :func:`default_pass_spp`).  ``cluster``: a Ray instance to use (and
    leave running: its workers are ended instead), else one started here."""

    def __init__(self, workers: Workers, settings, observers, cluster=None):
        self.spec = workers
        packed = None
        if workers.address is not None:
            envmap = getattr(workers.options, "envmap", None)
            packed = pack(workers.scene, workers.leave_out, (envmap,) if envmap else ())
        self.own_cluster = cluster is None
        if cluster is None:
            # Results in flight: two half films of up to 4 bins of RGB + weight, float32.
            pixels = sum(o.width * o.height for o in observers)
            cluster = ray_cluster.start(
                workers.workers,
                settings.threads,
                workers.address,
                pass_bytes=2 * 4 * 4 * 4 * pixels,
                scene_bytes=packed.nbytes if packed else 0,
            )
        self.cluster = cluster
        #: The settings of the render, driver's and workers': spp mode's passes
        #: sized for the workers (:func:`default_pass_spp`).
        self.settings = settings = default_pass_spp(settings, cluster.workers)
        self.ready_info: list[dict] | None = None
        try:
            import ray

            t0 = time.perf_counter()
            job = WorkerJob(
                workers.scene, workers.params, observers, settings, workers.animation,
                workers.options,
            )  # fmt: skip
            #: The workers' job and scene in the object store, once: every
            #: worker's set-up (a restarted one's too) reads it from there.
            self.job_ref = ray.put((job, packed))
            self.actors, self.make = start_workers(cluster)
            self.setups = [a.setup.remote(self.job_ref) for a in self.actors]
            self.launch_seconds = time.perf_counter() - t0
        except BaseException:
            self.close()
            raise

    @property
    def workers(self) -> int:
        return self.cluster.workers

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """End the workers, and Ray where this pool started it."""
        import ray

        if ray.is_initialized():
            for actor in getattr(self, "actors", []):
                ray.kill(actor, no_restart=True)
        if self.own_cluster:
            self.cluster.stop()

    def replace(self, i: int):
        """Worker i anew (Ray will not restart the old one; ended to be sure)."""
        import ray

        ray.kill(self.actors[i], no_restart=True)
        self.actors[i] = self.make(i)
        return self.actors[i]

    def ready(self) -> list[dict]:
        """Every worker's :meth:`PassWorker.setup` (waited for once)."""
        if self.ready_info is None:
            t0 = time.perf_counter()
            self.ready_info = wait_ready(self.setups)
            self.ready_seconds = time.perf_counter() - t0
        return self.ready_info

    def run(
        self, renderer, progress: bool, driver=None, on_merged: Callable[[], None] | None = None
    ) -> dict:
        """Render ``renderer``'s passes on the workers, merged into it (then
        ``renderer.finish()`` as after ``renderer.run``); returns the stats of
        stats.json's "workers".  ``driver``: the checkpoints (mvpt.checkpoint,
        started by the caller), ``after_pass`` after each merge.  A worker's
        death is one line on stderr."""
        ready = self.ready()
        with progress_bar(progress) as bar:

            def notify(line: str) -> None:
                if bar is not None:
                    bar.console.print(f"mvpt: {line}")
                else:
                    print(f"mvpt: {line}", file=sys.stderr)

            kind = Adaptive if renderer.adaptive else Timed if renderer.timed else Planned
            planner = kind(renderer, bar)
            task = None
            if bar is not None:
                completed, total = planner.progress()
                name = f"{self.settings.method} [{len(renderer.observers)} views,"
                name += f" {self.workers} workers]"
                task = bar.add_task(name, total=total, completed=completed)
            merging = Merging(planner, renderer, bar, task, driver, on_merged)
            depth = 1 if renderer.timed or renderer.adaptive else 2
            scheduler = Scheduler(self.actors, self.replace, depth, notify, len(renderer.records),
                                  lambda actor: actor.setup.remote(self.job_ref))  # fmt: skip
            t_passes = time.perf_counter()
            stats = scheduler.run(merging)
            pass_seconds = time.perf_counter() - t_passes
        return {
            **self.cluster.stats(),
            # Beyond ray_start_seconds: the actors launched, then waited for
            # (their scene loaded) after the driver's own set-up.
            "launch_seconds": self.launch_seconds,
            "ready_wait_seconds": self.ready_seconds,
            "worker_setup_seconds": [w["setup_seconds"] for w in ready],
            "pass_loop_seconds": pass_seconds,
            "received_bytes": merging.received_bytes,
            "sums_bytes": merging.sums_bytes,
            "batches": merging.batches,
            # Of settle_seconds: adding into the renderer, and the checkpoints.
            "add_seconds": merging.add_seconds,
            "checkpoint_seconds": merging.checkpoint_seconds,
            "worker_compile_seconds": merging.worker_compile_seconds,
            **stats.as_dict(),
        }


def start_workers(c: ray_cluster.Cluster) -> tuple[list, Callable]:
    """One PassWorker actor per placement (restarted by Ray where its process
    dies; set up by the caller), and a function that builds slot i's anew."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    remote = ray.remote(max_restarts=-1, max_task_retries=0)(PassWorker)

    def make(i: int):
        p = c.placements[i]
        strategy = "SPREAD"
        if p.node is not None:
            strategy = NodeAffinitySchedulingStrategy(p.node, soft=True)
        return remote.options(num_cpus=p.threads, scheduling_strategy=strategy).remote(p.threads)

    return [make(i) for i in range(c.workers)], make


def wait_ready(setups: list) -> list[dict]:
    """Each worker's :meth:`PassWorker.setup` once its scene is loaded; a
    worker that fails to start raises its error (a scene it cannot load:
    the MvptError of one line)."""
    import ray
    from ray.exceptions import RayActorError, RayTaskError

    try:
        return ray.get(setups)
    except RayTaskError as e:
        raise (e.cause if isinstance(e.cause, Exception) else e) from None
    except RayActorError as e:
        first = str(e).strip().splitlines()[0]
        raise MvptError(f"a worker failed to start: {first}", key="workers") from None
