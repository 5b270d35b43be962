"""The reference: a long independent render in two halves, cached by a hash of the job.

A reference folder holds ``views/NAME.exr`` (the mean of the halves),
``halves/NAME-a.exr`` and ``halves/NAME-b.exr`` and ``reference.json`` (the job
key, its hash, the observers, spp, seconds, the budget it was rendered for).
The halves let the metrics subtract the reference's own noise.  ``--reference
DIR`` also accepts the output of ``mvpt render`` (``views/*.exr`` and
``stats.json``; no halves, so no noise correction).

Cache: ``$MVPT_CACHE/references/HASH/`` (default ``~/.cache/mvpt``); the hash
covers the scene source (for a file its path, its content's SHA-256 and that of
the files an XML names; the ``-D`` parameters; ``--animation`` and
``--envmap``: mvpt.jobkey), the observers, ``max_depth``, the animation
(an animated job's reference is rendered with it) and :data:`EPOCH`.  A cached reference is
reused when it was rendered for at least the budget now asked for.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MvptError
from ..io import read_exr, read_stats, write_exr, write_stats
from ..jobkey import animation_key, key_hash, observers_key, plain, scene_key
from ..observers import Observer

REFERENCE_SEEDS = (1_000_001, 1_000_002)
#: In every key: raised where references rendered before are no longer right
#: (2: before 2026-12-25 the film summed all passes in one float32 sum, and a
#: long reference's lights came out up to 0.2 % off: mvpt.film.Film.add_samples).
EPOCH = 2
#: Observer fields that must agree between a reference and the job.
GEOMETRY = ("origin", "target", "up", "fov", "aperture_radius", "focus_distance")


@dataclass
class Reference:
    images: dict[str, np.ndarray]
    halves: tuple[dict, dict] | None
    meta: dict
    path: Path | None = None
    cached: bool = False
    source: str = "rendered"  # "rendered", "cache" or "given"


def cache_root() -> Path:
    """``$MVPT_CACHE/references`` (default ``~/.cache/mvpt/references``)."""
    base = os.environ.get("MVPT_CACHE") or Path.home() / ".cache" / "mvpt"
    return Path(base).expanduser() / "references"


def job_key(
    source: str, params: dict, observers: list[Observer], max_depth: int, animation=None,
    envmap: str | None = None, animation_name: str | None = None,
) -> dict:  # fmt: skip
    """What a reference depends on (the sampler and seed do not change its
    expectation): the scene and its content and import options (mvpt.jobkey),
    observers, max_depth, the animation (where there is one)."""
    key = {**scene_key(source, params, envmap, animation_name), "max_depth": max_depth}
    key["epoch"] = EPOCH
    key["observers"] = observers_key(observers)
    if animation is not None:
        key["animation"] = animation_key(animation)
    return plain(key)


job_hash = key_hash


def save(folder: Path, ref: Reference) -> Path:
    """Write ``ref`` as a reference folder (replacing what was there)."""
    if folder.exists():
        shutil.rmtree(folder)
    for name, img in ref.images.items():
        write_exr(folder / "views" / f"{name}.exr", img)
    if ref.halves is not None:
        for tag, half in zip("ab", ref.halves, strict=True):
            for name, img in half.items():
                write_exr(folder / "halves" / f"{name}-{tag}.exr", img)
    write_stats(folder / "reference.json", ref.meta)
    return folder


def load(folder: Path) -> Reference:
    """Read a reference folder (ours, or the output of ``mvpt render``)."""
    views = folder / "views"
    files = sorted(views.glob("*.exr")) if views.is_dir() else []
    if not files:
        raise MvptError(f"{folder} is not a reference: it has no views/*.exr", key="--reference")
    images = {p.stem: read_exr(p) for p in files}
    meta_path = folder / "reference.json"
    if meta_path.is_file():
        meta = read_stats(meta_path)
    elif (folder / "stats.json").is_file():
        meta = {"render_stats": read_stats(folder / "stats.json")}
    else:
        meta = {}
    halves = None
    if all((folder / "halves" / f"{n}-{t}.exr").is_file() for n in images for t in "ab"):
        halves = tuple(
            {n: read_exr(folder / "halves" / f"{n}-{t}.exr") for n in images} for t in "ab"
        )
    return Reference(images, halves, meta, path=folder, cached=True, source="given")


def check(ref: Reference, key: dict, observers: list[Observer]) -> None:
    """Refuse a reference that does not belong to this job, with a one-line reason."""
    where = f"reference {ref.path}" if ref.path else "reference"
    names = [o.name for o in observers]
    if sorted(ref.images) != sorted(names):
        raise MvptError(
            f"{where} has views {', '.join(sorted(ref.images))} but the job's observers are"
            f" {', '.join(names)}",
            key="--reference",
        )
    for o in observers:
        h, w = ref.images[o.name].shape[:2]
        if (w, h) != (o.width, o.height):
            raise MvptError(
                f"{where}: view {o.name!r} is {w}x{h} but the job renders it at"
                f" {o.width}x{o.height}",
                key="--reference",
            )
    old = ref.meta.get("key") or {}
    stats = ref.meta.get("render_stats") or {}
    scene = old.get("scene") or stats.get("scene")
    if scene and scene != key["scene"]:
        raise MvptError(f"{where} is of scene {scene}, not {key['scene']}", key="--reference")
    depth = old.get("max_depth") or stats.get("max_depth")
    if depth and depth != key["max_depth"]:
        raise MvptError(
            f"{where} has max_depth {depth} but the job has {key['max_depth']}", key="--reference"
        )
    if old.get("scene_sha256") and old["scene_sha256"] != key.get("scene_sha256"):
        raise MvptError(f"{where}: the scene file changed since it was rendered", key="--reference")
    if old and old.get("animation") != key.get("animation"):
        if key.get("animation") is None:
            how = "with an animation, but this job's scene is still"
        elif old.get("animation") is None:
            how = "of the scene still, but this job animates it"
        else:
            how = "with another animation"
        raise MvptError(f"{where} was rendered {how}", key="--reference")
    for o_old in old.get("observers") or []:
        new = next((x for x in key["observers"] if x["name"] == o_old["name"]), None)
        for f in GEOMETRY:
            if new is not None and not np.allclose(o_old[f], new[f], rtol=1e-6, atol=1e-6):
                raise MvptError(
                    f"{where}: view {o_old['name']!r} has {f} {o_old[f]} but the job's has"
                    f" {new[f]}",
                    key="--reference",
                )


def _enough(meta: dict, budget: dict) -> bool:
    old = meta.get("budget") or {}
    if "spp" in budget:
        return old.get("spp", 0) >= budget["spp"]
    return old.get("seconds", 0) >= budget["seconds"] or meta.get("seconds", 0) >= budget["seconds"]


def cached(key: dict, budget: dict) -> Reference | None:
    """The cached reference of this job if one rendered for at least ``budget`` exists."""
    folder = cache_root() / job_hash(key)
    if not (folder / "reference.json").is_file():
        return None
    try:
        ref = load(folder)
    except (MvptError, OSError, ValueError):
        return None
    if ref.meta.get("key") != key or not _enough(ref.meta, budget):
        return None
    ref.source = "cache"
    return ref


def render(scene, observers, settings, key: dict, budget: dict, log, animation=None) -> Reference:
    """Render a two-half independent reference for ``budget`` ({"seconds"} or {"spp"}),
    the scene moved by ``animation`` (None: still)."""
    from .equal_time import render_one
    from .methods import settings_for

    halves, seconds, spp = [], 0.0, 0.0
    for seed in REFERENCE_SEEDS:
        if "spp" in budget:
            half = settings_for(settings, "independent", spp=max(1, budget["spp"] // 2), seed=seed)
        else:
            half = settings_for(settings, "independent", seconds=budget["seconds"] / 2, seed=seed)
        run = render_one(scene, observers, half, animation)
        halves.append(run.images)
        seconds += run.seconds
        spp += min(run.spp.values())
    images = {n: 0.5 * (halves[0][n] + halves[1][n]) for n in halves[0]}
    meta = {"key": key, "hash": job_hash(key), "budget": budget, "spp": spp, "seconds": seconds}
    log(f"reference: rendered {spp:.0f} spp in {seconds:.1f} s")
    return Reference(images, (halves[0], halves[1]), meta)
