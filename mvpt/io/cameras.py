"""Camera files: NeRF ``transforms.json`` and COLMAP text models, read as observers
and written from them.

Read (``--cameras PATH``, :func:`read_cameras`):

* ``transforms.json`` in the NeRF-synthetic, nerfstudio and instant-ngp
  conventions: ``frames[].transform_matrix`` camera-to-world in the OpenGL
  convention (x right, y up, the camera looks down -z); the focal length from
  ``x_fov`` (degrees), ``fl_x`` (pixels) or ``camera_angle_x`` (radians), in
  that order (instant-ngp's), else from the y ones; ``cx, cy, w, h``; each key
  at the top level or per frame (a frame's own wins).  Film size: ``w, h``,
  else the size of the frame's image where it exists, else the job's
  ``resolution`` (default 256x256).  Names: the file_path stems.
* a COLMAP text model (``cameras.txt``, ``images.txt``; a folder holding them,
  or a project folder with ``sparse/0``): world-to-camera ``qw qx qy qz tx ty
  tz`` in the OpenCV convention (x right, y down, z forward), camera centre
  ``C = -R^T t``; PINHOLE and SIMPLE_PINHOLE cameras (and the distorted models
  with all distortion parameters 0).

Written (``--export nerf,colmap``): the same formats for the rendered views
(:func:`write_nerf`, :func:`write_colmap`).  A thin lens is written as the
pinhole at its centre (neither format has an aperture).

Intrinsics in every format, in pixels from the image's top-left corner (the
centre of pixel (0, 0) is (0.5, 0.5)): focal ``f = W / (2 tan(fov_x / 2))``,
principal point ``(cx, cy)`` = :attr:`Observer.principal_point` (None: ``(W/2,
H/2)``).  Films have square pixels, so ``fl_x`` and ``fl_y`` must agree.  A
film point (x, y) is the ray direction ``right (x - cx) / f + up (cy - y) / f +
forward`` (OpenCV: ``K^-1 (x, y, 1)``).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from PIL import Image

from mvpt.errors import MvptError
from mvpt.observers import Observer

#: Relative difference of fl_x and fl_y accepted as square pixels.
SQUARE_PIXEL_TOLERANCE = 1e-3
#: |R^T R - I| accepted for the rotation of a camera-to-world matrix.
ROTATION_TOLERANCE = 1e-4

_NAME_CHARS = re.compile(r"[^A-Za-z0-9_.-]")


def read_cameras(path: str | Path) -> list[Observer]:
    """Observers from a NeRF ``transforms.json`` or a COLMAP text model (file or folder)."""
    p = Path(path).expanduser()
    if not p.exists():
        raise MvptError(
            "camera file not found; give a transforms.json or a COLMAP model folder",
            key="cameras",
            source=str(p),
        )
    if p.is_dir():
        found = _colmap_folder(p)
        if (p / "transforms.json").is_file():
            if found is not None:
                raise MvptError(
                    "holds both transforms.json and a COLMAP model; name the file to read",
                    key="cameras",
                    source=str(p),
                )
            return read_nerf(p / "transforms.json")
        if found is not None:
            return read_colmap(found)
        raise MvptError(
            "no transforms.json, cameras.txt/images.txt or sparse/0 in this folder",
            key="cameras",
            source=str(p),
        )
    if p.suffix.lower() == ".json":
        return read_nerf(p)
    if p.name in ("cameras.txt", "images.txt"):
        return read_colmap(p.parent)
    if p.suffix.lower() == ".bin":
        raise _binary_model(p)
    raise MvptError(
        "not a camera file mvpt reads: give a transforms.json, or COLMAP's cameras.txt,"
        " images.txt or their folder",
        key="cameras",
        source=str(p),
    )


# ---------------------------------------------------------------------------
# Shared: observer <-> pose and intrinsics
# ---------------------------------------------------------------------------


def focal_pixels(obs: Observer) -> float:
    """Focal length in pixels: W / (2 tan(fov_x / 2))."""
    return 0.5 * obs.width / math.tan(math.radians(obs.fov) / 2)


def principal_point(obs: Observer) -> tuple[float, float]:
    """(cx, cy) in pixels from the top-left corner (the film centre where None)."""
    if obs.principal_point is None:
        return (0.5 * obs.width, 0.5 * obs.height)
    return (float(obs.principal_point[0]), float(obs.principal_point[1]))


def camera_to_world_opengl(obs: Observer) -> np.ndarray:
    """4x4 camera-to-world matrix, OpenGL camera: columns right, up, back (-forward), origin."""
    right, up, forward = obs.basis()
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = right, up, -forward
    m[:3, 3] = obs.origin
    return m


def world_to_camera_opencv(obs: Observer) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with x_cam = R x_world + t, OpenCV camera: rows right, down, forward."""
    right, up, forward = obs.basis()
    rot = np.stack([right, -up, forward])
    return rot, -rot @ np.asarray(obs.origin, dtype=float)


def _observer(
    name: str,
    origin: np.ndarray,
    up: np.ndarray,
    forward: np.ndarray,
    size: tuple[int, int] | None,
    focal: float | None,
    center: tuple[float, float] | None,
) -> Observer:
    """An Observer at ``origin`` looking along ``forward`` with ``up`` up; ``focal``
    and ``center`` in pixels of a film ``size``; None: the Observer defaults.  The
    right axis follows (the readers check that the file's is up x back)."""
    fields: dict[str, Any] = {}
    if size is not None:
        fields["width"], fields["height"] = size
    w = fields.get("width", Observer.width)
    h = fields.get("height", Observer.height)
    if focal is not None:
        fields["fov"] = math.degrees(2.0 * math.atan(0.5 * w / focal))
    if center is not None and (center[0] != 0.5 * w or center[1] != 0.5 * h):
        fields["principal_point"] = (float(center[0]), float(center[1]))
    o = np.asarray(origin, dtype=float)
    return Observer(
        name=name,
        origin=_vec(o),
        target=_vec(o + forward),
        up=_vec(up),
        **fields,
    )


def _vec(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def _check_rotation(rot: np.ndarray, key: str, source: str, what: str) -> None:
    err = float(np.abs(rot.T @ rot - np.eye(3)).max())
    if not err <= ROTATION_TOLERANCE or np.linalg.det(rot) < 0:
        raise MvptError(
            f"is not a rotation (|R^T R - I| = {err:.2g}, det {np.linalg.det(rot):.3g}); give a"
            f" rigid {what} without scale or mirroring",
            key=key,
            source=source,
        )


def _names(paths: list[str], source: str) -> list[str]:
    """Observer names from image paths: the stems, or (where stems repeat) the
    paths without extension, folders joined by '-'; other characters become '_'."""

    def clean(s: str, i: int) -> str:
        s = _NAME_CHARS.sub("_", s).strip(".")
        return s or f"view{i}"

    parts = [PurePosixPath(p.replace("\\", "/")) for p in paths]
    names = [clean(p.stem, i) for i, p in enumerate(parts)]
    if len(set(names)) < len(names):
        names = [
            clean("-".join([*[q for q in p.parent.parts if q not in (".", "/")], p.stem]), i)
            for i, p in enumerate(parts)
        ]
    seen: dict[str, int] = {}
    for i, n in enumerate(names):
        if n in seen:
            raise MvptError(
                f"frames {seen[n]} and {i} are both named {n!r} (from {paths[seen[n]]!r} and"
                f" {paths[i]!r}); give the images distinct file names",
                key="cameras",
                source=source,
            )
        seen[n] = i
    return names


def _square_focal(fx: float | None, fy: float | None, key: str, source: str) -> float | None:
    if fx is not None and fy is not None:
        if abs(fx - fy) > SQUARE_PIXEL_TOLERANCE * max(abs(fx), abs(fy)):
            raise MvptError(
                f"fl_x = {fx:g} and fl_y = {fy:g} differ: mvpt's films have square pixels;"
                " resample the images to square pixels (or set fl_y = fl_x)",
                key=key,
                source=source,
            )
    f = fx if fx is not None else fy
    if f is not None and not (math.isfinite(f) and f > 0):
        raise MvptError(f"focal length must be > 0, got {f!r}", key=key, source=source)
    return f


# ---------------------------------------------------------------------------
# NeRF transforms.json
# ---------------------------------------------------------------------------

#: Per-frame keys that, where nonzero, mean a distorted (non-pinhole) camera.
_DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2")
_PINHOLE_MODELS = ("OPENCV", "PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL")


def _read_json(path: Path) -> Any:
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MvptError("camera file not found", key="cameras", source=source) from None
    except UnicodeDecodeError:
        raise MvptError("is not UTF-8 text", key="cameras", source=source) from None
    except OSError as e:
        raise MvptError(f"cannot read: {e.strerror}", key="cameras", source=source) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise MvptError(
            f"not valid JSON: {e.msg} (column {e.colno}); fix the file", source=f"{path}:{e.lineno}"
        ) from None


def _number(table: dict, name: str, key: str, source: str) -> float | None:
    if name not in table:
        return None
    v = table[name]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise MvptError(f"must be a finite number, got {v!r}", key=key, source=source)
    return float(v)


def _int(table: dict, name: str, key: str, source: str) -> int | None:
    v = _number(table, name, key, source)
    if v is None:
        return None
    if v != int(v) or v < 1:
        raise MvptError(f"must be a whole number >= 1 (pixels), got {v!r}", key=key, source=source)
    return int(v)


def _image_size(folder: Path, file_path: str) -> tuple[int, int] | None:
    """(W, H) of the frame's image if it is there and readable (a path without
    extension: .png, as NeRF-synthetic files and nerfstudio's blender parser have it)."""
    p = folder / file_path.replace("\\", "/")
    if not p.suffix:
        p = p.with_suffix(".png")
    try:
        with Image.open(p) as im:
            return im.size
    except OSError:
        return None


def read_nerf(path: str | Path) -> list[Observer]:
    """Observers of a NeRF ``transforms.json`` (see the module's docstring)."""
    path = Path(path)
    source = str(path)
    data = _read_json(path)
    if not isinstance(data, dict):
        raise MvptError("must be a JSON object with a 'frames' array", source=source)
    frames = data.get("frames")
    if not isinstance(frames, list) or not frames:
        raise MvptError(
            "has no 'frames' array: a transforms.json lists its cameras in 'frames'",
            key="frames",
            source=source,
        )
    _check_camera_model(data, "", source)
    paths, poses, intrinsics = [], [], []
    for i, frame in enumerate(frames):
        key = f"frames[{i}]"
        if not isinstance(frame, dict):
            raise MvptError("must be an object", key=key, source=source)
        file_path = frame.get("file_path")
        if not isinstance(file_path, str):
            raise MvptError(
                "file_path is missing (the frame's image path, relative to the json)",
                key=f"{key}.file_path",
                source=source,
            )
        _check_camera_model(frame, f"{key}.", source)
        paths.append(file_path)
        poses.append(_pose_opengl(frame, f"{key}.transform_matrix", source))
        intrinsics.append(_intrinsics(data, frame, key, source, path.parent, file_path))
    names = _names(paths, source)
    out = []
    for name, (origin, up, forward), (size, focal, center) in zip(
        names, poses, intrinsics, strict=True
    ):
        out.append(_observer(name, origin, up, forward, size, focal, center))
    return out


def _check_camera_model(table: dict, prefix: str, source: str) -> None:
    model = table.get("camera_model")
    if model is not None and model not in _PINHOLE_MODELS:
        raise MvptError(
            f"camera model {model!r} is not a pinhole; mvpt renders pinhole cameras"
            f" ({', '.join(_PINHOLE_MODELS)} without distortion)",
            key=f"{prefix}camera_model",
            source=source,
        )
    for name in ("is_fisheye", "ftheta_p0"):
        if table.get(name):
            raise MvptError(
                "is a fisheye camera; mvpt renders pinhole cameras",
                key=f"{prefix}{name}",
                source=source,
            )
    for name in _DISTORTION_KEYS:
        v = _number(table, name, f"{prefix}{name}", source)
        if v:
            raise MvptError(
                f"is {v:g}: a distorted camera; mvpt renders pinhole cameras, set the"
                " distortion to 0 to render undistorted views with these poses",
                key=f"{prefix}{name}",
                source=source,
            )
    params = table.get("distortion_params")
    if params is not None and (not isinstance(params, list) or any(params)):
        raise MvptError(
            f"is {params!r}: a distorted camera; mvpt renders pinhole cameras, set the"
            " distortion to 0 to render undistorted views with these poses",
            key=f"{prefix}distortion_params",
            source=source,
        )


def _pose_opengl(frame: dict, key: str, source: str):
    """(origin, up, forward) of an OpenGL camera-to-world matrix."""
    m = frame.get("transform_matrix")
    if m is None:
        raise MvptError(
            "is missing (the camera-to-world 4x4 matrix, OpenGL convention)",
            key=key,
            source=source,
        )
    try:
        a = np.array(m, dtype=float)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape not in ((4, 4), (3, 4)) or not np.all(np.isfinite(a)):
        raise MvptError(
            f"must be a 4x4 (or 3x4) array of finite numbers, got {json.dumps(m)[:60]}",
            key=key,
            source=source,
        )
    if a.shape == (4, 4) and np.abs(a[3] - [0, 0, 0, 1]).max() > ROTATION_TOLERANCE:
        raise MvptError(
            f"last row is {a[3].tolist()}, not [0, 0, 0, 1]: not a camera pose",
            key=key,
            source=source,
        )
    rot = a[:3, :3]
    _check_rotation(rot, key, source, "camera-to-world matrix")
    # OpenGL camera: x right, y up, looking down -z.
    return a[:3, 3], rot[:, 1], -rot[:, 2]


def _intrinsics(data: dict, frame: dict, key: str, source: str, folder: Path, file_path: str):
    """(size or None, focal in pixels, principal point or None) of one frame; a
    frame's own keys win over the top level's.  Without a size (no w, h, no image)
    the film is the Observer's default and only angles can give the focal length."""

    def get(name, reader=_number):
        if name in frame:
            return reader(frame, name, f"{key}.{name}", source), f"{key}.{name}"
        return reader(data, name, name, source), name

    (w, kw), (h, kh) = get("w", _int), get("h", _int)
    if (w is None) != (h is None):
        raise MvptError(
            "has only one of w and h; give both (the image size in pixels)",
            key=kw if w is None else kh,
            source=source,
        )
    size = (w, h) if w is not None else _image_size(folder, file_path)
    film = size or (Observer.width, Observer.height)

    def focal(axis: str, extent: int) -> float | None:
        # instant-ngp's order: x_fov (degrees), fl_x (pixels), camera_angle_x (radians),
        # from the frame where it has any of them, else from the top level.
        names = (f"{axis}_fov", f"fl_{axis}", f"camera_angle_{axis}")
        table, prefix = (frame, f"{key}.") if any(n in frame for n in names) else (data, "")
        (deg, kdeg), (fl, kfl), (rad, krad) = (
            (_number(table, n, prefix + n, source), prefix + n) for n in names
        )
        if deg is None and fl is not None:
            if size is None:
                raise MvptError(
                    f"fl_{axis} is in pixels of an image of unknown size; give w and h",
                    key=kfl,
                    source=source,
                )
            return fl
        angle, k = (math.radians(deg), kdeg) if deg is not None else (rad, krad)
        if angle is None:
            return None
        if not 0 < angle < math.pi:
            raise MvptError(
                f"field of view must lie in (0, 180) degrees, got {math.degrees(angle):g}",
                key=k,
                source=source,
            )
        return 0.5 * extent / math.tan(0.5 * angle)

    f = _square_focal(focal("x", film[0]), focal("y", film[1]), f"{key}.fl_y", source)
    if f is None:
        raise MvptError(
            "no focal length: give camera_angle_x (radians), x_fov (degrees) or fl_x (pixels,"
            " with w and h)",
            key=f"{key}.camera_angle_x",
            source=source,
        )
    (cx, kcx), (cy, _) = get("cx"), get("cy")
    if (cx is not None or cy is not None) and size is None:
        raise MvptError(
            "cx, cy are in pixels of an image of unknown size; give w and h",
            key=kcx,
            source=source,
        )
    center = None
    if size is not None:
        center = (0.5 * size[0] if cx is None else cx, 0.5 * size[1] if cy is None else cy)
    return size, f, center


def write_nerf(
    folder: str | Path,
    observers: list[Observer],
    image_paths: list[str],
    test_share: float | None = None,
) -> list[Path]:
    """Write ``folder/transforms.json`` for views whose images are ``image_paths``
    (relative to ``folder``, with extension), as nerfstudio's ``nerfstudio-data`` and
    instant-ngp read it: ``camera_model``, ``fl_x, fl_y, cx, cy, w, h`` and
    ``camera_angle_x`` (each at the top level where all views share it, else per
    frame), frames with ``file_path`` and the OpenGL ``transform_matrix``.

    ``test_share`` (0 < s < 1) holds out that share of the views, evenly spaced
    (:func:`split_views`): ``train_filenames``, ``val_filenames`` and
    ``test_filenames`` in transforms.json (nerfstudio; val = test) and
    ``transforms_train.json``, ``transforms_val.json``, ``transforms_test.json``
    in the NeRF-synthetic layout (file_path without extension, ``.png`` added by
    nerfstudio's blender parser, instant-ngp and 3D Gaussian splatting).
    Returns the files written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if len(image_paths) != len(observers):
        raise ValueError("one image path per observer")
    per_view = [_nerf_intrinsics(o) for o in observers]
    # A key all views share goes to the top level, others into every frame; a
    # frame's cx, cy bring its w, h (instant-ngp divides them by the frame's own).
    shared = {k: v for k, v in per_view[0].items() if all(p[k] == v for p in per_view)}
    own = [k for k in per_view[0] if k not in shared]
    if "cx" in own or "cy" in own:
        own = ["w", "h", *[k for k in own if k not in ("w", "h")]]
    top: dict[str, Any] = {"camera_model": "PINHOLE", **shared}

    def frames(paths: list[str], indices: list[int]) -> list[dict]:
        out = []
        for i in indices:
            frame: dict[str, Any] = {"file_path": paths[i]}
            frame.update({k: per_view[i][k] for k in own})
            frame["transform_matrix"] = camera_to_world_opengl(observers[i]).tolist()
            out.append(frame)
        return out

    everything = list(range(len(observers)))
    meta = {**top, "frames": frames(image_paths, everything)}
    written = []
    if test_share is not None:
        train, test = split_views(len(observers), test_share)
        meta["train_filenames"] = [image_paths[i] for i in train]
        meta["val_filenames"] = [image_paths[i] for i in test]
        meta["test_filenames"] = [image_paths[i] for i in test]
        bare = ["./" + str(PurePosixPath(p).with_suffix("")) for p in image_paths]
        for split, indices in (("train", train), ("val", test), ("test", test)):
            path = folder / f"transforms_{split}.json"
            _write_json(path, {**top, "frames": frames(bare, indices)})
            written.append(path)
    path = folder / "transforms.json"
    _write_json(path, meta)
    return [path, *written]


def split_views(count: int, test_share: float) -> tuple[list[int], list[int]]:
    """(train, test) view indices: round(share * count) test views (at least one, and
    one view left to train on), evenly spaced, the j-th at floor((j + 1/2) count / n)."""
    if not 0 < test_share < 1:
        raise MvptError(f"must lie in (0, 1), got {test_share!r}", key="export_split")
    if count < 2:
        raise MvptError("a train/test split needs at least 2 views", key="export_split")
    n_test = min(max(1, round(test_share * count)), count - 1)
    test = sorted({int((j + 0.5) * count / n_test) for j in range(n_test)})
    train = [i for i in range(count) if i not in set(test)]
    return train, test


def _nerf_intrinsics(obs: Observer) -> dict[str, Any]:
    f = focal_pixels(obs)
    cx, cy = principal_point(obs)
    return {
        "w": obs.width,
        "h": obs.height,
        "fl_x": f,
        "fl_y": f,
        "cx": cx,
        "cy": cy,
        "camera_angle_x": math.radians(obs.fov),
    }


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n")


# ---------------------------------------------------------------------------
# COLMAP text model
# ---------------------------------------------------------------------------

#: COLMAP camera models: parameter names; the distortion parameters follow the
#: four (or three) pinhole ones and must be 0.
_COLMAP_MODELS = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
    "FULL_OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
}


def _colmap_folder(p: Path) -> Path | None:
    """The folder of a COLMAP model at or under ``p`` (itself, or sparse/0)."""
    for folder in (p, p / "sparse" / "0", p / "sparse"):
        if (folder / "cameras.txt").is_file() or (folder / "images.txt").is_file():
            return folder
        if (folder / "cameras.bin").is_file():
            raise _binary_model(folder / "cameras.bin")
    return None


def _binary_model(p: Path) -> MvptError:
    return MvptError(
        "is a binary COLMAP model; convert it to text first: colmap model_converter"
        f" --input_path {p.parent} --output_path {p.parent} --output_type TXT",
        key="cameras",
        source=str(p),
    )


def _data_lines(path: Path):
    """(line number, fields) of a COLMAP text file's lines, comments and blanks kept
    as empty field lists (images.txt's POINTS2D line may be empty)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MvptError(
            f"is missing: a COLMAP text model needs cameras.txt and images.txt in {path.parent}",
            key="cameras",
            source=str(path),
        ) from None
    except (OSError, UnicodeDecodeError) as e:
        raise MvptError(f"cannot read: {e}", key="cameras", source=str(path)) from None
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        yield n, ([] if s.startswith("#") else s.split()), s.startswith("#")


def _read_colmap_cameras(path: Path) -> dict[int, tuple[tuple[int, int], float, tuple]]:
    cameras = {}
    for n, fields, _ in _data_lines(path):
        if not fields:
            continue
        where = f"{path}:{n}"
        if len(fields) < 4:
            raise MvptError(
                "expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]", key="cameras", source=where
            )
        model = fields[1]
        names = _COLMAP_MODELS.get(model)
        if names is None:
            raise MvptError(
                f"camera model {model} is not a pinhole; mvpt renders PINHOLE and SIMPLE_PINHOLE"
                " cameras (undistort with colmap image_undistorter first)",
                key="cameras",
                source=where,
            )
        try:
            cam_id, w, h = int(fields[0]), int(fields[2]), int(fields[3])
            params = [float(v) for v in fields[4:]]
        except ValueError:
            raise MvptError(
                "expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[] (numbers)",
                key="cameras",
                source=where,
            ) from None
        if len(params) != len(names):
            raise MvptError(
                f"{model} takes {len(names)} parameters ({' '.join(names)}), got {len(params)}",
                key="cameras",
                source=where,
            )
        if w < 1 or h < 1 or not all(math.isfinite(v) for v in params):
            raise MvptError(
                "needs a positive size and finite parameters", key="cameras", source=where
            )
        values = dict(zip(names, params, strict=True))
        pinhole = {"f", "fx", "fy", "cx", "cy"}
        distortion = {k: v for k, v in values.items() if k not in pinhole and v != 0.0}
        if distortion:
            k, v = next(iter(distortion.items()))
            raise MvptError(
                f"{model} camera {cam_id} has distortion ({k} = {v:g}); mvpt renders pinhole"
                " cameras: undistort with colmap image_undistorter (it writes PINHOLE)",
                key="cameras",
                source=where,
            )
        fx = values.get("fx", values.get("f"))
        fy = values.get("fy", values.get("f"))
        f = _square_focal(fx, fy, "cameras", where)
        cameras[cam_id] = ((w, h), f, (values["cx"], values["cy"]))
    return cameras


def read_colmap(folder: str | Path) -> list[Observer]:
    """Observers of a COLMAP text model: ``folder/cameras.txt`` and ``folder/images.txt``."""
    folder = Path(folder)
    cameras = _read_colmap_cameras(folder / "cameras.txt")
    path = folder / "images.txt"
    rows = []
    lines = _data_lines(path)
    for n, fields, comment in lines:
        if comment or not fields:
            continue
        where = f"{path}:{n}"
        if len(fields) < 10:
            raise MvptError(
                "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME (then a POINTS2D line)",
                key="cameras",
                source=where,
            )
        try:
            q = np.array([float(v) for v in fields[1:5]])
            t = np.array([float(v) for v in fields[5:8]])
            cam_id = int(fields[8])
        except ValueError:
            raise MvptError(
                "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME (numbers)",
                key="cameras",
                source=where,
            ) from None
        norm = float(np.linalg.norm(q))
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t)) and norm > 1e-12):
            raise MvptError(
                "needs a nonzero quaternion and a finite translation", key="cameras", source=where
            )
        if cam_id not in cameras:
            raise MvptError(f"camera {cam_id} is not in cameras.txt", key="cameras", source=where)
        rows.append((" ".join(fields[9:]), quaternion_to_rotation(q / norm), t, cam_id))
        next(lines, None)  # the POINTS2D line that follows every image line
    if not rows:
        raise MvptError("lists no images", key="cameras", source=str(path))
    names = _names([r[0] for r in rows], str(path))
    out = []
    for name, (_, rot, t, cam_id) in zip(names, rows, strict=True):
        size, f, center = cameras[cam_id]
        # x_cam = R x_world + t: the camera's axes are R's rows, its centre -R^T t.
        origin = -rot.T @ t
        out.append(_observer(name, origin, -rot[1], rot[2], size, f, center))
    return out


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z) (COLMAP's qvec2rotmat)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method:
    the largest of 1 + trace and 1 + 2 R_ii - trace under the square root)."""
    r = np.asarray(rot, dtype=float)
    t = np.trace(r)
    i = int(np.argmax([t, r[0, 0], r[1, 1], r[2, 2]]))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif i == 1:
        s = 2.0 * math.sqrt(1.0 + 2 * r[0, 0] - t)
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif i == 2:
        s = 2.0 * math.sqrt(1.0 + 2 * r[1, 1] - t)
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + 2 * r[2, 2] - t)
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def write_colmap(
    folder: str | Path, observers: list[Observer], image_names: list[str]
) -> list[Path]:
    """Write a COLMAP text model of the views into ``folder``: cameras.txt (one
    PINHOLE camera per distinct film and intrinsics), images.txt (world-to-camera
    poses, ``image_names`` relative to the image folder, empty POINTS2D lines) and
    an empty points3D.txt.  Returns the files written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if len(image_names) != len(observers):
        raise ValueError("one image name per observer")
    camera_ids: dict[tuple, int] = {}
    image_lines = []
    for i, (obs, name) in enumerate(zip(observers, image_names, strict=True), 1):
        f = focal_pixels(obs)
        cx, cy = principal_point(obs)
        params = (obs.width, obs.height, f, f, cx, cy)
        cam_id = camera_ids.setdefault(params, len(camera_ids) + 1)
        rot, t = world_to_camera_opencv(obs)
        q = rotation_to_quaternion(rot)
        values = " ".join(repr(float(v)) for v in (*q, *t))
        image_lines += [f"{i} {values} {cam_id} {name}", ""]
    cam_lines = [
        f"{cid} PINHOLE {w} {h} " + " ".join(repr(float(v)) for v in rest)
        for (w, h, *rest), cid in camera_ids.items()
    ]
    files = {
        "cameras.txt": [
            "# Camera list with one line of data per camera:",
            "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
            f"# Number of cameras: {len(cam_lines)}",
            *cam_lines,
        ],
        "images.txt": [
            "# Image list with two lines of data per image:",
            "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
            "#   POINTS2D[] as (X, Y, POINT3D_ID)",
            f"# Number of images: {len(observers)}, mean observations per image: 0",
            *image_lines,
        ],
        "points3D.txt": [
            "# 3D point list with one line of data per point:",
            "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
            "# Number of points: 0, mean track length: 0",
        ],
    }
    written = []
    for name, lines in files.items():
        path = folder / name
        path.write_text("\n".join(lines) + "\n")
        written.append(path)
    return written
