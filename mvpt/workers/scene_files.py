"""A scene file's folder shipped to workers on other machines.

The driver zips the folder of the scene file (its meshes, textures and
included files resolve from there), leaving out the render's output folder,
hidden folders and caches, and puts it in Ray's object store once; each
worker extracts it once per node, under the temporary folder by its digest
(a restarted worker, or a second one on the node, finds it there), and loads
the scene from its copy.  Local workers read the scene where it is.
"""

from __future__ import annotations

import hashlib
import io
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import MvptError

#: Largest scene folder shipped (bytes): more is a folder the scene does not
#: live alone in, or one a cluster should read from a shared file system.
MAX_SCENE_BYTES = 2 << 30
SKIPPED_FOLDERS = ("__pycache__",)


#: Where files the scene needs from outside its folder (an environment map)
#: go in the zip.
EXTRA = ".mvpt-extra"


@dataclass(frozen=True)
class PackedScene:
    """The zipped folder of a scene file, the file's path inside it, and
    where the other files given travel (their path: the path inside)."""

    data: bytes
    digest: str
    relative: str
    extras: dict = field(default_factory=dict)

    @property
    def nbytes(self) -> int:
        return len(self.data)


def scene_folder(scene: str) -> Path | None:
    """The folder a scene file's references resolve from; None for built-ins."""
    path = Path(scene).expanduser()
    return path.resolve().parent if path.is_file() else None


def pack(
    scene: str, leave_out: tuple[str | Path, ...] = (), extra: tuple[str, ...] = ()
) -> PackedScene | None:
    """The scene file's folder zipped (None for a built-in scene), without the
    folders in ``leave_out`` (the output folder) and hidden ones; and the
    files in ``extra`` (an environment map) that are not in it."""
    folder = scene_folder(scene)
    if folder is None:
        return None
    skip = {Path(p).resolve() for p in leave_out}
    files, total = [], 0
    for root, dirs, names in os.walk(folder):
        here = Path(root)
        dirs[:] = sorted(
            d
            for d in dirs
            if not d.startswith(".") and d not in SKIPPED_FOLDERS and here / d not in skip
        )
        for name in sorted(names):
            path = here / name
            if path.is_file():
                total += path.stat().st_size
                files.append(path)
        if total > MAX_SCENE_BYTES:
            raise MvptError(
                f"the scene's folder {folder} holds more than {MAX_SCENE_BYTES >> 30} GiB; workers"
                " on a cluster get the whole folder: put the scene in a folder of its own",
                key="scene",
            )
    buffer = io.BytesIO()
    # Stored, not deflated: meshes and textures are mostly compressed already.
    extras = {}
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as zf:
        for path in files:
            zf.write(path, path.relative_to(folder).as_posix())
        for i, name in enumerate(extra):
            path = Path(name).expanduser().resolve()
            if path.is_relative_to(folder) and path in files:
                extras[name] = path.relative_to(folder).as_posix()
            elif path.is_file():
                extras[name] = f"{EXTRA}/{i}/{path.name}"
                zf.write(path, extras[name])
    data = buffer.getvalue()
    relative = Path(scene).expanduser().resolve().relative_to(folder).as_posix()
    return PackedScene(data, hashlib.sha256(data).hexdigest()[:16], relative, extras)


def unpack(packed: PackedScene, root: str | None = None) -> str:
    """The path of the scene file in this node's copy of its folder (extracted
    once per node, under ``root`` or the temporary folder); the extra files'
    copies are beside it (:func:`extra_path`)."""
    base = Path(root or tempfile.gettempdir()) / "mvpt-scenes"
    target = base / packed.digest
    if not target.is_dir():
        base.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=base, prefix=f".{packed.digest}-"))
        with zipfile.ZipFile(io.BytesIO(packed.data)) as zf:
            zf.extractall(staging)
        try:
            staging.rename(target)
        except OSError:  # another worker of this node was first
            shutil.rmtree(staging, ignore_errors=True)
    return str(target / packed.relative)


def extra_path(packed: PackedScene, scene_path: str, name: str) -> str:
    """Where extra file ``name`` is in the copy whose scene file is ``scene_path``."""
    inside = packed.extras.get(name)
    if inside is None:
        return name
    root = Path(scene_path)
    for _ in Path(packed.relative).parts:
        root = root.parent
    return str(root / inside)
