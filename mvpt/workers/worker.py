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

from .scene_files import PackedScene, extra_path, unpack
from .scheduler import Done, PassTask
from .transit import InTransit, MapPayload


@dataclass
class WorkerJob:
    """What a worker needs to build the driver's renderer: the scene (name or
    file, its XML parameters, its importer's options), the observers and
    settings resolved on the driver, and the job file's animation (None: the
    scene's own)."""

    scene: str
    params: dict[str, str]
    observers: list
    settings: Any
    animation: Any = None
    #: What the scene's importer takes (mvpt.scene.loader.ImportOptions).
    options: Any = None


class PassWorker:
    """A Ray actor (made remote by mvpt.workers.driver): one render's passes.

    Built empty; :meth:`setup` loads the scene and builds the renderer (the
    driver calls it first, and again after Ray has restarted the actor: a
    constructor's arguments from the object store are Ray's to keep for
    restarts, and it warns about them on the terminal)."""

    def __init__(self, threads: int):
        self.threads, self.renderer, self.info = threads, None, None

    def setup(self, spec: tuple[WorkerJob, PackedScene | None]) -> dict:
        """Load the scene of ``spec`` = (job, packed scene) (from this node's
        copy of the packed one, where given) and build the renderer; returns
        the worker's pid, threads, set-up seconds and the scene file loaded."""
        t0 = time.perf_counter()
        job, packed = spec
        from .. import backend

        backend.set_backend(job.settings.backend)
        import drjit as dr

        dr.set_thread_count(self.threads)
        from ..integrators.renderer import Renderer, bound_animation
        from ..scene.loader import load_scene

        options = job.options
        scene_path = job.scene
        if packed is not None:
            scene_path = unpack(packed)
            if options is not None and options.envmap is not None:
                options = replace(options, envmap=extra_path(packed, scene_path, options.envmap))
        loaded = load_scene(scene_path, job.params, options)
        animation = job.animation if job.animation is not None else loaded.animation
        self.renderer = Renderer(loaded.scene, job.observers, job.settings, None, False, False)
        # Bound for the actor's life (its process ends with the render).
        self.bound = bound_animation(animation, loaded.scene)
        self.renderer.set_motion(self.bound.__enter__())
        self.info = {
            "pid": os.getpid(),
            "threads": self.threads,
            "setup_seconds": time.perf_counter() - t0,
            "scene": scene_path,
        }
        return self.info

    def pid(self) -> int:
        return os.getpid()

    def run(self, task: PassTask) -> Done:
        """Pass ``task.index`` of ``task.spp`` alone (``task.payload``: the spp
        of the passes before it, where its film points start, or an adaptive
        pass's MapPayload); its sums as they travel (mvpt.workers.transit)."""
        if self.renderer is None:
            raise RuntimeError("a pass sent to a worker not set up")
        t0 = time.perf_counter()
        before, adaptive_map = task.payload, None
        if isinstance(before, MapPayload):
            before, adaptive_map = before.before, before.adaptive_map()
        sums = self.renderer.render_pass_sums(task.index, task.spp, before, adaptive_map)
        # Time mode's pass size is the driver's to grow, not this pass's.
        state = {k: v for k, v in sums.state.items() if k != "time_pass_spp"}
        sums = InTransit.of(replace(sums, state=state))
        return Done(os.getpid(), time.perf_counter() - t0, sums)
