"""The equal-time driver: renders of one scene and rig, each for the same wall time.

Every comparison of our methods at equal time goes through here (``mvpt demo``,
``mvpt compare``, the scripts in ``bench/``):

* :func:`warm_up`: one untimed pass of each job first, so that the JIT compiles
  its kernels there and not inside a timed budget;
* :func:`in_turn`: the timed renders, a pass of each at a time
  (:func:`mvpt.integrators.render_interleaved`): every job runs under the same
  machine load and counts only its own time against its budget;
* :func:`halves`: each job as two independent halves (seeds s and s + 1), whose
  difference estimates the error without a reference (:func:`halves_rmse`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..job import RenderSettings
from ..observers import Observer

#: A time budget this small stops after the first pass.
WARM_UP_SECONDS = 1e-6


@dataclass
class Run:
    """One finished render: images by view name, its own wall seconds, spp per view, stats."""

    method: str
    images: dict[str, np.ndarray]
    seconds: float
    spp: dict[str, float]
    stats: dict = field(default_factory=dict)
    settings: RenderSettings | None = None


def _run(name: str | None, settings: RenderSettings, images: dict, stats: dict, seconds) -> Run:
    return Run(
        name or settings.method,
        {k: np.asarray(v, np.float32) for k, v in images.items()},
        seconds,
        {k: float(v) for k, v in stats.get("spp", {}).items()},
        stats,
        settings,
    )


def render_one(
    scene, observers: list[Observer], settings: RenderSettings, animation=None, name=None
) -> Run:
    """One render on its own (references, fixed-spp runs), timed here."""
    from ..integrators import render_job

    t0 = time.perf_counter()
    images, stats = render_job(scene, observers, settings, animation=animation)
    return _run(name, settings, images, stats, time.perf_counter() - t0)


def warm_up(
    scene, observers: list[Observer], jobs: list[RenderSettings], animation=None,
    fill_spp: int | None = None,
) -> list[float]:  # fmt: skip
    """Untimed: one pass of each job, in turn; with ``fill_spp``, then a render of
    that many spp each (a whole wavefront, its memory touched once before the
    timed renders reach that size).  Returns each job's warm-up seconds."""
    return [w["warm_up_seconds"] for w in _warm_up(scene, observers, jobs, animation, fill_spp)]


def _warm_up(scene, observers, jobs, animation=None, fill_spp=None) -> list[dict]:
    """:func:`warm_up`; per job its seconds and its kernel compile seconds.  A
    measured share choice's pilots get a pass each too (their films are
    kernels of their own: mvpt.integrators.choice.warm_up_jobs)."""
    from ..integrators import render_interleaved
    from ..integrators.choice import warm_up_jobs

    first = [replace(s, time=WARM_UP_SECONDS, quiet=True).validate() for s in jobs]
    rounds = [render_interleaved(scene, observers, first, animation)]
    if fill_spp:
        fill = [replace(s, time=None, spp=fill_spp).validate() for s in first]
        rounds.append(render_interleaved(scene, observers, fill, animation))
    out = []
    for s, done in zip(first, zip(*rounds, strict=True), strict=True):
        for pilot, films in warm_up_jobs(s, observers):
            done += tuple(render_interleaved(scene, films, [pilot.validate()], animation))
        out.append(
            {
                "warm_up_seconds": sum(stats["seconds"] for _, stats in done),
                "compile_seconds": sum(stats["compile_seconds"] for _, stats in done),
            }
        )
    return out


def with_warm_up(run: Run, warm: dict) -> Run:
    """``run`` with its warm-up in its stats: ``warm_up_seconds``, and the warm-up's
    compile time added to ``compile_seconds``."""
    run.stats["warm_up_seconds"] = warm["warm_up_seconds"]
    run.stats["compile_seconds"] = run.stats.get("compile_seconds", 0.0) + warm["compile_seconds"]
    return run


def in_turn(
    scene, observers: list[Observer], jobs: list[RenderSettings], animation=None,
    progress: bool = False, names: list[str] | None = None,
) -> list[Run]:  # fmt: skip
    """Each job for its own ``time`` (or ``spp``), a pass of each at a time;
    ``Run.seconds`` is the job's own time.  ``names`` label the runs (default:
    their methods)."""
    from ..integrators import render_interleaved

    names = names or [None] * len(jobs)
    done = render_interleaved(scene, observers, jobs, animation, progress)
    return [
        _run(n, s, images, stats, stats["seconds"])
        for n, s, (images, stats) in zip(names, jobs, done, strict=True)
    ]


def race(
    scene, observers: list[Observer], jobs: list[RenderSettings], animation=None,
    progress: bool = False, names: list[str] | None = None,
) -> list[Run]:  # fmt: skip
    """:func:`warm_up`, then :func:`in_turn`: the jobs compared at equal time."""
    warm = _warm_up(scene, observers, jobs, animation)
    runs = in_turn(scene, observers, jobs, animation, progress, names)
    return [with_warm_up(r, w) for r, w in zip(runs, warm, strict=True)]


def halves(
    scene, observers: list[Observer], jobs: list[RenderSettings], seconds: float,
    animation=None, progress: bool = False,
) -> list[tuple[Run, Run]]:  # fmt: skip
    """Each job for ``seconds`` as two halves (seconds / 2 each, seeds s and s + 1),
    all halves in turn after one warm-up pass of each job (in the first half's
    stats: :func:`with_warm_up`)."""
    split = [
        replace(s, time=seconds / 2, seed=s.seed + i).validate() for s in jobs for i in range(2)
    ]
    warm = _warm_up(scene, observers, split[::2], animation)
    runs = in_turn(scene, observers, split, animation, progress)
    firsts = [with_warm_up(r, w) for r, w in zip(runs[::2], warm, strict=True)]
    return list(zip(firsts, runs[1::2], strict=True))


def tone(x: np.ndarray) -> np.ndarray:
    """The fixed tone map of the tone-mapped errors: clip to [0, 1], gamma 2.2."""
    return np.clip(x, 0.0, 1.0) ** (1 / 2.2)


def halves_rmse(a: np.ndarray, b: np.ndarray, tonemapped: bool = False) -> float:
    """RMSE of the mean of two independent halves, sqrt(mean((a - b)^2) / 4): exact in
    expectation for an unbiased estimator; tone-mapped, approximate (the tone map is not
    linear) but insensitive to fireflies."""
    if tonemapped:
        a, b = tone(a), tone(b)
    return float(np.sqrt(np.mean((a - b) ** 2) / 4.0))
