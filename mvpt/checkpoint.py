"""Checkpoints: OUT/checkpoint/ after passes, ``--resume OUT``, Ctrl-C.

After a pass (every pass, or the first pass ``--checkpoint-every SECONDS``
after the last checkpoint) :class:`Checkpoints` writes the render's pass
sums (mvpt.integrators.sums) and a manifest into OUT/checkpoint/, written to
temporary names and renamed, so that a crash never leaves half a
checkpoint, and refreshes the previews OUT/views/NAME.png.  A checkpoint
that cannot be written (a full disk, no permission) stops the render with
one line; the last good one stays.  Ctrl-C: the pass in progress is
finished, a checkpoint and the images are written, the render stops (a
second Ctrl-C stops at once).

``--resume OUT`` (:func:`open_resume`) refuses with one line a checkpoint of
another job, naming what differs (the scene's content, an observer, a
setting: :func:`job_key`), of other mvpt or Mitsuba versions, or a damaged
one; the render then goes on from the passes done.  Format and checks:
docs/checkpoints.md.
"""

from __future__ import annotations

import datetime
import signal
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from . import __version__
from .errors import MvptError
from .integrators.sums import PassSums
from .jobkey import animation_key, key_hash, observers_key, plain, scene_key

#: The checkpoint folder under OUT.
FOLDER = "checkpoint"
#: Render settings that change how a render runs, not its sums.
NOT_IN_KEY = ("quiet", "threads", "backend", "method_asked")
#: Versions that must agree between a checkpoint and the resumed render.
SAME_VERSIONS = ("mvpt", "mitsuba")


def versions() -> dict[str, str]:
    import drjit as dr
    import mitsuba as mi

    return {"mvpt": __version__, "mitsuba": mi.__version__, "drjit": dr.__version__}


def job_key(job, source: str, observers, settings, animation) -> dict:
    """What a render's sums depend on: the scene and its content, the
    observers, the animation, the render settings (but NOT_IN_KEY)."""
    key: dict[str, Any] = {
        **scene_key(source, job.params, job.envmap, job.animation_name),
        "observers": observers_key(observers),
    }
    key["animation"] = animation_key(animation)
    values = asdict(settings)
    for name in NOT_IN_KEY:
        values.pop(name, None)
    key["settings"] = values
    return plain(key)


def difference(old: dict, new: dict) -> str | None:
    """The first way job key ``new`` differs from ``old``, in words (None: the same)."""
    if old.get("scene") != new.get("scene"):
        return f"its scene is {old.get('scene')}, this job's {new.get('scene')}"
    if old.get("scene_sha256") != new.get("scene_sha256"):
        return "the scene file changed since"
    files_old, files_new = old.get("scene_files") or {}, new.get("scene_files") or {}
    for name in sorted(set(files_old) | set(files_new)):
        if files_old.get(name) != files_new.get(name):
            return f"the scene's file {name} changed since"
    for name, flag in (("animation_name", "--animation"), ("envmap", "--envmap")):
        if old.get(name) != new.get(name):
            return f"{flag} is {old.get(name)!r} there, {new.get(name)!r} here"
    if old.get("envmap_sha256") != new.get("envmap_sha256"):
        return "the environment map changed since"
    params_old, params_new = old.get("params") or {}, new.get("params") or {}
    for name in sorted(set(params_old) | set(params_new)):
        if params_old.get(name) != params_new.get(name):
            return f"-D {name} is {params_old.get(name)!r} there, {params_new.get(name)!r} here"
    obs_old, obs_new = old.get("observers") or [], new.get("observers") or []
    if len(obs_old) != len(obs_new):
        return f"it has {len(obs_old)} observers, this job {len(obs_new)}"
    for a, b in zip(obs_old, obs_new, strict=True):
        for field in [*a, *(f for f in b if f not in a)]:  # (in declaration order)
            if a.get(field) != b.get(field):
                return (
                    f"observer {b.get('name')!r} has {field} {a.get(field)} there,"
                    f" {b.get(field)} here"
                )
    if old.get("animation") != new.get("animation"):
        return "the animation differs"
    for name, value in _flat(old.get("settings") or {}).items():
        other = _flat(new.get("settings") or {}).get(name)
        if value != other:
            return f"setting {name} is {value} there, {other} here"
    if old != new:
        return "the jobs differ"
    return None


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def open_resume(out_dir: str | Path, key: dict) -> tuple[PassSums, dict]:
    """The sums and manifest of OUT/checkpoint/, checked against this job's
    ``key`` and the versions; one-line MvptError otherwise."""
    folder = Path(out_dir) / FOLDER
    where = f"--resume {out_dir}"
    try:
        manifest = PassSums.read_manifest(folder)
        if "job" not in manifest:
            raise MvptError(f"{folder} holds no render checkpoint")
        mine = versions()
        for name in SAME_VERSIONS:
            theirs = (manifest.get("versions") or {}).get(name)
            if theirs != mine[name]:
                raise MvptError(
                    f"the checkpoint was written by {name} {theirs}, this is {mine[name]}:"
                    " render again without --resume"
                )
        why = difference(manifest["job"], key)
        if why is not None:
            raise MvptError(f"the checkpoint is of another job: {why}")
        sums = PassSums.load(folder)
    except MvptError as e:
        raise MvptError(f"{where}: {e}") from None
    return sums, manifest


def read_recipe(out_dir: str | Path) -> dict:
    """How the checkpoint's job was given on the command line (``mvpt render
    --resume OUT`` alone rebuilds it): job_file, defines, options."""
    try:
        manifest = PassSums.read_manifest(Path(out_dir) / FOLDER)
    except MvptError as e:
        raise MvptError(f"--resume {out_dir}: {e}") from None
    recipe = manifest.get("recipe")
    if not recipe:
        raise MvptError(
            f"--resume {out_dir}: the checkpoint was written from Python, not by 'mvpt render':"
            " give the job (file and flags) again"
        )
    return recipe


class Checkpoints:
    """A render's checkpoints (the ``driver`` of mvpt.integrators.renderer.render_job).

    ``every``: seconds between checkpoints (None or 0: after every pass);
    ``resume``: sums to start from; ``preview(images)``: writes the views'
    PNGs; ``recipe``: how the CLI gave the job (the manifest keeps it)."""

    def __init__(
        self,
        out_dir: str | Path,
        key: dict,
        every: float | None = None,
        resume: PassSums | None = None,
        preview=None,
        recipe: dict | None = None,
        log=None,
    ):
        self.out_dir = Path(out_dir)
        self.folder = self.out_dir / FOLDER
        self.key, self.every, self.resume = key, every or 0.0, resume
        self.preview, self.recipe = preview, recipe
        self.log = log or (lambda line: print(line, file=sys.stderr))
        self.last_write = time.monotonic()
        #: Ctrl-C: stop after the pass in progress (a second one: at once).
        self.stop_requested = False
        self.interrupted = False
        self._old_handler = None
        #: Seconds and bytes of each checkpoint written (bench, stats).
        self.written: list[tuple[float, int]] = []

    # -- the driver ---------------------------------------------------------------
    def start(self, renderer) -> None:
        if self.resume is not None:
            renderer.add_sums(self.resume)
        self.last_write = time.monotonic()
        if threading.current_thread() is threading.main_thread():
            self._old_handler = signal.signal(signal.SIGINT, self._on_sigint)

    def after_pass(self, renderer) -> bool:
        """Write a checkpoint where one is due (or asked for by Ctrl-C); True: stop."""
        due = time.monotonic() - self.last_write >= self.every
        if due or self.stop_requested or self._finished(renderer):
            self.write(renderer)
        if self.stop_requested:
            self.interrupted = True
            return True
        return False

    def close(self) -> None:
        """Put Ctrl-C back as it was."""
        if self._old_handler is not None:
            signal.signal(signal.SIGINT, self._old_handler)
            self._old_handler = None

    def _finished(self, renderer) -> bool:
        """Whether the render ends after this pass (its last pass is checkpointed too)."""
        left = (renderer.settings.time or 0.0) - renderer.seconds
        return renderer.next_spp(left) == 0

    def _on_sigint(self, signum, frame) -> None:
        if self.stop_requested:
            raise KeyboardInterrupt
        self.stop_requested = True
        self.log(
            "mvpt: interrupted: finishing the pass, then writing a checkpoint and the images"
            " (Ctrl-C again: stop now, keeping the last checkpoint)"
        )

    # -- files --------------------------------------------------------------------
    def manifest(self, sums: PassSums, renderer) -> dict:
        return {
            "job_hash": key_hash(self.key),
            "job": self.key,
            "recipe": self.recipe,
            "passes_done": len(sums.records),
            "seeds": {"seed": renderer.settings.seed},
            "seconds": sums.counters.get("seconds", 0.0),
            "versions": versions(),
            "written": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        }

    def write(self, renderer) -> None:
        """OUT/checkpoint/ of the passes so far, then the previews.  A failure
        is one line (the last good checkpoint is left as it was)."""
        t0 = time.perf_counter()
        sums = renderer.sums()
        try:
            sums.save(self.folder, self.manifest(sums, renderer))
        except MvptError as e:
            kept = "the last good checkpoint is kept" if self.written else "no checkpoint yet"
            raise MvptError(f"--out {self.out_dir}: {e} ({kept})") from None
        if self.preview is not None:
            try:
                self.preview(renderer.preview())
            except OSError as e:
                raise MvptError(f"--out {self.out_dir}: previews not written: {e}") from None
        self.written.append((time.perf_counter() - t0, sums.nbytes))
        self.last_write = time.monotonic()
