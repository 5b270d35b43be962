"""The worker: a Ray actor holding a loaded scene and a Renderer.

Each worker process loads the scene once (from its node's copy of the
scene's folder on a cluster, mvpt.workers.scene_files), builds the same
Renderer as the driver's (the observers and settings are the driver's,
resolved there) with ``threads`` Dr.Jit threads, and renders the passes it
is given alone (``Renderer.render_pass_sums``): its kernels compile in its
first pass and stay in its memory for the next ones (and on its node's disk,
Dr.Jit's kernel cache in ~/.drjit, where a restarted worker finds them).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, replace
from typing import Any

from .scene_files import PackedScene, unpack
from .scheduler import Done, PassTask
from .transit import InTransit


@dataclass
class WorkerJob:
    """What a worker needs to build the driver's renderer: the scene (name or
    file, its XML parameters), the observers and settings resolved on the
    driver, and the job file's animation (None: the scene's own)."""

    scene: str
    params: dict[str, str]
    observers: list
    settings: Any
    animation: Any = None


class PassWorker:
    """A Ray actor (made remote by mvpt.workers.driver): one render's passes."""

    def __init__(self, job: WorkerJob, threads: int, packed: PackedScene | None = None):
        t0 = time.perf_counter()
        self.threads, self.scene_path, self.failure = threads, job.scene, None
        try:
            self.setup(job, threads, packed)
        except Exception as e:  # raised by ready(): Ray keeps only the text of __init__'s
            self.failure = e
        self.setup_seconds = time.perf_counter() - t0

    def setup(self, job: WorkerJob, threads: int, packed: PackedScene | None) -> None:
        from .. import backend

        backend.set_backend(job.settings.backend)
        import drjit as dr

        dr.set_thread_count(threads)
        from ..integrators.renderer import Renderer, bound_animation
        from ..scene.loader import load_scene

        if packed is not None:
            self.scene_path = unpack(packed)
        loaded = load_scene(self.scene_path, job.params)
        animation = job.animation if job.animation is not None else loaded.animation
        self.renderer = Renderer(loaded.scene, job.observers, job.settings, None, False, False)
        # Bound for the actor's life (its process ends with the render).
        self.bound = bound_animation(animation, loaded.scene)
        self.renderer.set_motion(self.bound.__enter__())

    def ready(self) -> dict:
        """The worker's pid, threads, set-up seconds and the scene file it
        loaded; raises what its set-up raised (a scene it cannot load)."""
        if self.failure is not None:
            raise self.failure
        return {
            "pid": os.getpid(),
            "threads": self.threads,
            "setup_seconds": self.setup_seconds,
            "scene": self.scene_path,
        }

    def pid(self) -> int:
        return os.getpid()

    def run(self, task: PassTask) -> Done:
        """Pass ``task.index`` of ``task.spp`` alone (``task.payload``: the spp
        of the passes before it, where its film points start); its sums as
        they travel (mvpt.workers.transit)."""
        if self.failure is not None:
            raise self.failure
        t0 = time.perf_counter()
        sums = self.renderer.render_pass_sums(task.index, task.spp, before=task.payload)
        # Time mode's pass size is the driver's to grow, not this pass's.
        state = {k: v for k, v in sums.state.items() if k != "time_pass_spp"}
        sums = InTransit.of(replace(sums, state=state))
        return Done(os.getpid(), time.perf_counter() - t0, sums)
