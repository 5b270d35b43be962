"""Camera files (NeRF transforms.json, COLMAP text models) and quilts.

Written views are read back as the same rays; loaders written here after the
conventions of nerfstudio's ``nerfstudio-data`` and ``blender`` data parsers
and of COLMAP (not the packages) recover the poses and intrinsics; broken
files give one-line errors naming the file, the frame or line and the key.
"""

import json
import math

import mitsuba as mi
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from mvpt.api import resolve_observers
from mvpt.camera import CameraArray
from mvpt.cli import app
from mvpt.errors import MvptError
from mvpt.io import read_cameras, to_srgb8, write_colmap, write_nerf, write_png, write_quilt
from mvpt.io.cameras import read_colmap, read_nerf, split_views
from mvpt.io.quilt import assemble_quilt, quilt_layout, quilt_name
from mvpt.job import Job, load_job
from mvpt.observers import Observer

#: Cameras of every kind the formats carry: shared film, another film, shifted
#: principal points (off-axis), an up vector not orthogonal to the view direction.
OBSERVERS = [
    Observer("front", (0.1, 0.2, 3.9), (0, 0, 0), (0, 1, 0), fov=40, width=64, height=48),
    Observer("high", (1.0, 2.5, 3.0), (0.3, 0, 0), (0, 1, 0.2), fov=60, width=64, height=48),
    Observer(
        "shifted", (-2, 0.5, 1), (0, 0.2, 0), (0, 1, 0), fov=35, width=40, height=30,
        principal_point=(12.5, 20.0),
    ),
    Observer(
        "below", (0.5, -3, 0.5), (0, 0, 0), (0, 0, 1), fov=50, width=64, height=48,
        principal_point=(40.0, 10.25),
    ),
]  # fmt: skip
CENTRED = [o for o in OBSERVERS if o.principal_point is None]


def _film_points(obs, n=16, seed=0):
    """Film points (pixels, from the top-left corner) over the whole film."""
    u = np.random.default_rng(seed).random((n, 2))
    return u * [obs.width, obs.height]


def _ray(obs, x, y):
    """The documented convention (mvpt.io.cameras): direction right (x - cx) / f +
    up (cy - y) / f + forward, f = W / (2 tan(fov / 2)), normalised; origin."""
    right, up, fwd = obs.basis()
    f = 0.5 * obs.width / math.tan(math.radians(obs.fov) / 2)
    cx, cy = obs.principal_point or (0.5 * obs.width, 0.5 * obs.height)
    d = right * (x - cx) / f + up * (cy - y) / f + fwd
    return np.asarray(obs.origin, float), d / np.linalg.norm(d)


def _assert_same_rays(a: Observer, b: Observer, tol: float):
    assert (a.width, a.height) == (b.width, b.height)
    for x, y in _film_points(a):
        (oa, da), (ob, db) = _ray(a, x, y), _ray(b, x, y)
        assert np.abs(oa - ob).max() < tol and np.abs(da - db).max() < tol


def _images(folder, observers):
    """Stand-in view images: the files the exports point at must exist."""
    names = []
    for o in observers:
        write_png(folder / f"{o.name}.png", np.zeros((o.height, o.width, 3), np.float32))
        names.append(f"{o.name}.png")
    return names


# ---------------------------------------------------------------------------
# NeRF transforms.json
# ---------------------------------------------------------------------------


def test_nerf_round_trip_gives_the_same_rays(tmp_path):
    write_nerf(tmp_path, OBSERVERS, _images(tmp_path, OBSERVERS))
    back = read_nerf(tmp_path / "transforms.json")
    assert [o.name for o in back] == [o.name for o in OBSERVERS]
    for a, b in zip(OBSERVERS, back, strict=True):
        assert abs(a.fov - b.fov) < 1e-9
        assert np.abs(np.subtract(a.origin, b.origin)).max() < 1e-9
        assert np.abs(np.array(a.basis()) - np.array(b.basis())).max() < 1e-9
        if a.principal_point is None:
            assert b.principal_point is None  # centred stays on the default path
        else:
            assert np.allclose(a.principal_point, b.principal_point, rtol=0, atol=1e-9)
        _assert_same_rays(a, b, 1e-9)
    # The folder and read_cameras find the same file.
    assert read_cameras(tmp_path) == back


def test_renderer_rays_follow_the_documented_convention(variant):
    """CameraArray.sample_ray (the renderer) against the convention the files use,
    centred and shifted principal points."""
    assert len(CENTRED) < len(OBSERVERS)
    cams = CameraArray(OBSERVERS)
    for k, obs in enumerate(OBSERVERS):
        pts = _film_points(obs, 64, seed=k)
        ray = cams.sample_ray(mi.UInt32(k), mi.Point2f(pts[:, 0], pts[:, 1]), mi.Point2f(0.5, 0.5))
        d, o = np.array(ray.d).T, np.array(ray.o).T
        for i, (x, y) in enumerate(pts):
            origin, ref = _ray(obs, x, y)
            assert np.abs(d[i] - ref).max() < 1e-5
            assert np.linalg.norm(np.cross(o[i] - origin, ref)) < 1e-5  # on the ray


def test_shared_intrinsics_at_the_top_level(tmp_path):
    """Each intrinsic at the top level where all views share it; a frame's own cx, cy
    come with its w, h (instant-ngp divides cx by the w beside it)."""
    twins = [CENTRED[0], Observer(**{**CENTRED[0].__dict__, "name": "twin"})]
    write_nerf(tmp_path, twins, _images(tmp_path, twins))
    meta = json.loads((tmp_path / "transforms.json").read_text())
    assert meta["w"] == 64 and meta["h"] == 48 and meta["camera_model"] == "PINHOLE"
    assert set(meta["frames"][0]) == {"file_path", "transform_matrix"}
    write_nerf(tmp_path, CENTRED, _images(tmp_path, CENTRED))  # one film, two fovs
    meta = json.loads((tmp_path / "transforms.json").read_text())
    assert (meta["w"], meta["cx"]) == (64, 32.0) and "fl_x" not in meta
    assert all({"fl_x", "fl_y", "camera_angle_x"} <= set(f) for f in meta["frames"])
    assert not any("w" in f for f in meta["frames"])
    write_nerf(tmp_path, OBSERVERS, _images(tmp_path, OBSERVERS))
    meta = json.loads((tmp_path / "transforms.json").read_text())
    assert "cx" not in meta and all({"fl_x", "cx", "w", "h"} <= set(f) for f in meta["frames"])


def _nerfstudio_load(folder, split):
    """nerfstudio's ``nerfstudio-data`` parser, as it reads transforms.json: a
    top-level intrinsic is fixed for every frame, else each frame's; file_path
    relative to the json's folder (the image must exist); ``{split}_filenames``
    select the frames.  Returns [(file name, c2w, fx, fy, cx, cy, w, h)]."""
    meta = json.loads((folder / "transforms.json").read_text())
    keys = ("fl_x", "fl_y", "cx", "cy", "w", "h")
    selected = {str(folder / p) for p in meta[f"{split}_filenames"]}
    out = []
    for frame in meta["frames"]:
        fname = folder / frame["file_path"]
        assert fname.exists()
        if str(fname) not in selected:
            continue
        intr = [float(meta[k]) if k in meta else float(frame[k]) for k in keys]
        out.append((fname.name, np.array(frame["transform_matrix"])[:3, :4], *intr))
    return out


def _nerfstudio_ray(c2w, fx, fy, cx, cy, x, y):
    """nerfstudio's perspective camera ray at image coordinates (x, y): camera
    direction ((x - cx) / fx, -(y - cy) / fy, -1), rotated by c2w; origin c2w[:, 3]."""
    d = c2w[:, :3] @ np.array([(x - cx) / fx, -(y - cy) / fy, -1.0])
    return c2w[:, 3], d / np.linalg.norm(d)


def test_nerfstudio_parser_recovers_poses_and_intrinsics(tmp_path):
    views = [o for o in OBSERVERS for _ in range(2)]
    views = [
        Observer(**{**o.__dict__, "name": f"{o.name}{i}"}) for i, o in enumerate(views)
    ]  # 8 views, 2 per camera
    write_nerf(tmp_path, views, _images(tmp_path, views), test_share=0.25)
    meta = json.loads((tmp_path / "transforms.json").read_text())
    train, test = split_views(8, 0.25)
    assert test == [2, 6] and train == [0, 1, 3, 4, 5, 7]
    assert meta["val_filenames"] == meta["test_filenames"] == ["high2.png", "below6.png"]
    by_name = {f"{o.name}.png": o for o in views}
    for split, count in (("train", 6), ("val", 2), ("test", 2)):
        loaded = _nerfstudio_load(tmp_path, split)
        assert len(loaded) == count
        for fname, c2w, fx, fy, cx, cy, w, h in loaded:
            obs = by_name[fname]
            assert (w, h) == (obs.width, obs.height) and fx == fy
            for x, y in _film_points(obs):
                o_ref, d_ref = _ray(obs, x, y)
                o, d = _nerfstudio_ray(c2w, fx, fy, cx, cy, x, y)
                assert np.abs(o - o_ref).max() < 1e-6 and np.abs(d - d_ref).max() < 1e-6


def test_blender_parser_recovers_poses_and_intrinsics(tmp_path):
    """nerfstudio's ``blender`` parser (and NeRF's load_blender): transforms_{split}.json,
    the image at file_path + ".png", its size from the file, focal 0.5 W / tan(0.5
    camera_angle_x) at the top level, the principal point at the centre."""
    views = [Observer(**{**o.__dict__, "fov": 45.0}) for o in CENTRED]
    write_nerf(tmp_path, views, _images(tmp_path, views), test_share=0.5)
    seen = []
    for split in ("train", "val", "test"):
        meta = json.loads((tmp_path / f"transforms_{split}.json").read_text())
        for frame in meta["frames"]:
            fname = tmp_path / (frame["file_path"].replace("./", "") + ".png")
            with Image.open(fname) as im:
                w, h = im.size
            focal = 0.5 * w / np.tan(0.5 * float(meta["camera_angle_x"]))
            c2w = np.array(frame["transform_matrix"], dtype=float)[:3]
            obs = next(o for o in views if o.name == fname.stem)
            seen.append(obs.name)
            for x, y in _film_points(obs):
                o_ref, d_ref = _ray(obs, x, y)
                o, d = _nerfstudio_ray(c2w, focal, focal, w / 2, h / 2, x, y)
                assert np.abs(o - o_ref).max() < 1e-6 and np.abs(d - d_ref).max() < 1e-6
    assert sorted(seen) == sorted(["front", "high", "high"])  # val = test


def test_reads_nerf_synthetic_files(tmp_path):
    """NeRF synthetic: camera_angle_x alone, file_path without extension, the size
    from the image; identity pose: at the origin looking down -z, y up."""
    angle = 0.6911112070083618
    m = np.eye(4)
    m[:3, 3] = [0.5, -1.0, 4.0]
    frames = [{"file_path": "./train/r_0", "rotation": 0.0, "transform_matrix": m.tolist()}]
    (tmp_path / "transforms_train.json").write_text(
        json.dumps({"camera_angle_x": angle, "frames": frames})
    )
    (obs,) = read_nerf(tmp_path / "transforms_train.json")
    assert obs.name == "r_0" and (obs.width, obs.height) == (256, 256)  # no image: default
    assert abs(obs.fov - math.degrees(angle)) < 1e-9 and obs.principal_point is None
    right, up, fwd = obs.basis()
    assert np.allclose([right, up, fwd], [[1, 0, 0], [0, 1, 0], [0, 0, -1]], atol=1e-12)
    assert obs.origin == (0.5, -1.0, 4.0)
    write_png(tmp_path / "train" / "r_0.png", np.zeros((30, 40, 3), np.float32))
    (obs,) = read_nerf(tmp_path / "transforms_train.json")
    assert (obs.width, obs.height) == (40, 30) and abs(obs.fov - math.degrees(angle)) < 1e-9


def test_reads_instant_ngp_keys(tmp_path):
    """instant-ngp: x_fov in degrees before fl_x before camera_angle_x, a frame's own
    keys over the top level's, cx / w the principal point; OPENCV with zero distortion
    is a pinhole."""
    pose = np.eye(4).tolist()
    meta = {
        "camera_model": "OPENCV", "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0,
        "w": 80, "h": 60, "x_fov": 50.0, "camera_angle_x": 0.1, "cx": 40.0, "cy": 30.0,
        "frames": [
            {"file_path": "images/a.jpg", "transform_matrix": pose},
            {"file_path": "images/b.jpg", "transform_matrix": pose, "x_fov": 70.0},
            {"file_path": "images/c.jpg", "transform_matrix": pose, "cx": 30.0, "cy": 35.5,
             "fl_x": 100.0, "fl_y": 100.05, "camera_angle_x": 1.0},  # fl_x comes first
        ],
    }  # fmt: skip
    (tmp_path / "t.json").write_text(json.dumps(meta))
    a, b, c = read_nerf(tmp_path / "t.json")
    assert (a.name, b.name, c.name) == ("a", "b", "c")
    assert abs(a.fov - 50) < 1e-9 and abs(b.fov - 70) < 1e-9
    assert a.principal_point is None and b.principal_point is None
    assert abs(c.fov - math.degrees(2 * math.atan(40 / 100.0))) < 1e-9
    assert c.principal_point == (30.0, 35.5)


def test_repeated_stems_use_the_folders(tmp_path):
    pose = np.eye(4).tolist()
    frames = [{"file_path": f"./{s}/r_0", "transform_matrix": pose} for s in ("train", "test")]
    (tmp_path / "t.json").write_text(json.dumps({"camera_angle_x": 0.7, "frames": frames}))
    assert [o.name for o in read_nerf(tmp_path / "t.json")] == ["train-r_0", "test-r_0"]


def _frame(**extra):
    return {"file_path": "a.png", "transform_matrix": np.eye(4).tolist(), **extra}


NERF_ERRORS = [
    # (file text, the error's key (None: none), words in the message)
    ({"w": 8, "h": 8, "fl_x": 9, "frames": [_frame(), {"file_path": "b.png"}]},
     "frames[1].transform_matrix", ["is missing", "camera-to-world"]),
    ({"camera_angle_x": 0.5}, "frames", ["no 'frames'"]),
    ({"camera_angle_x": 0.5, "frames": [{"transform_matrix": np.eye(4).tolist()}]},
     "frames[0].file_path", ["missing"]),
    ({"frames": [_frame()]}, "frames[0].camera_angle_x", ["no focal length"]),
    ({"camera_model": "OPENCV", "k1": 0.01, "camera_angle_x": 0.5, "frames": [_frame()]},
     "k1", ["distorted", "set the distortion to 0"]),
    ({"camera_angle_x": 0.5, "frames": [_frame(p2=0.001)]}, "frames[0].p2", ["distorted"]),
    ({"camera_model": "OPENCV_FISHEYE", "camera_angle_x": 0.5, "frames": [_frame()]},
     "camera_model", ["not a pinhole"]),
    ({"w": 8, "h": 8, "fl_x": 9.0, "fl_y": 10.0, "frames": [_frame()]},
     "frames[0].fl_y", ["square pixels"]),
    ({"w": 8, "fl_x": 9.0, "frames": [_frame()]}, "h", ["only one of w and h"]),
    ({"fl_x": 9.0, "frames": [_frame()]}, "fl_x", ["unknown size", "give w and h"]),
    ({"camera_angle_x": 0.5, "frames": [_frame(transform_matrix=np.diag([2, 2, 2, 1]).tolist())]},
     "frames[0].transform_matrix", ["not a rotation"]),
    ({"camera_angle_x": 0.5, "frames": [_frame(transform_matrix=(2 * np.eye(4)).tolist())]},
     "frames[0].transform_matrix", ["last row", "not a camera pose"]),
    ({"camera_angle_x": 0.5, "frames": [_frame(transform_matrix=[[1, 0], [0, 1]])]},
     "frames[0].transform_matrix", ["4x4"]),
    ({"camera_angle_x": "wide", "frames": [_frame()]}, "camera_angle_x", ["finite number"]),
]  # fmt: skip


@pytest.mark.parametrize(("meta", "key", "words"), NERF_ERRORS)
def test_broken_transforms_json(tmp_path, meta, key, words):
    path = tmp_path / "transforms.json"
    path.write_text(json.dumps(meta))
    with pytest.raises(MvptError) as info:
        read_cameras(path)
    assert info.value.key == key and info.value.source == str(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}: ") and "\n" not in message
    for w in words:
        assert w in message


def test_bad_json_names_the_line(tmp_path):
    path = tmp_path / "transforms.json"
    path.write_text('{\n  "camera_angle_x": 0.5,\n  "frames": [\n    {"file_path": "a",}\n  ]\n}\n')
    with pytest.raises(MvptError) as info:
        read_cameras(path)
    assert info.value.source == f"{path}:4" and "not valid JSON" in str(info.value)
    assert "column" in str(info.value)


def test_missing_camera_file(tmp_path):
    with pytest.raises(MvptError, match="not found") as info:
        read_cameras(tmp_path / "nope.json")
    assert info.value.key == "cameras"
    with pytest.raises(MvptError, match="no transforms.json"):
        read_cameras(tmp_path)


# ---------------------------------------------------------------------------
# COLMAP text model
# ---------------------------------------------------------------------------


def _colmap_load(folder):
    """A COLMAP text model read as COLMAP documents it: cameras.txt CAMERA_ID MODEL W H
    PARAMS, images.txt two lines per image (IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID
    NAME, then POINTS2D), world-to-camera x_c = R(q) x_w + t.  Returns {name: (R, t, K,
    w, h)}."""

    def lines(name):
        text = (folder / name).read_text().splitlines()
        return [s for s in text if not s.startswith("#")]

    cams = {}
    for line in lines("cameras.txt"):
        cid, model, w, h, *p = line.split()
        assert model == "PINHOLE"
        fx, fy, cx, cy = map(float, p)
        cams[cid] = (np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), int(w), int(h))
    images = lines("images.txt")
    out = {}
    for head in images[0::2]:
        _, qw, qx, qy, qz, tx, ty, tz, cid, name = head.split()
        w, x, y, z = map(float, (qw, qx, qy, qz))
        rot = np.array(
            [
                [1 - 2 * y**2 - 2 * z**2, 2 * x * y - 2 * w * z, 2 * z * x + 2 * w * y],
                [2 * x * y + 2 * w * z, 1 - 2 * x**2 - 2 * z**2, 2 * y * z - 2 * w * x],
                [2 * z * x - 2 * w * y, 2 * y * z + 2 * w * x, 1 - 2 * x**2 - 2 * y**2],
            ]
        )
        out[name] = (rot, np.array([float(tx), float(ty), float(tz)]), *cams[cid])
    return out


def test_colmap_round_trip_gives_the_same_rays(tmp_path):
    names = [f"{o.name}.png" for o in OBSERVERS]
    written = write_colmap(tmp_path / "sparse" / "0", OBSERVERS, names)
    assert [p.name for p in written] == ["cameras.txt", "images.txt", "points3D.txt"]
    assert "Number of points: 0" in (tmp_path / "sparse" / "0" / "points3D.txt").read_text()
    cameras = (tmp_path / "sparse" / "0" / "cameras.txt").read_text()
    assert cameras.count("PINHOLE") == 4  # the two front cameras differ in their fov
    for back in (read_cameras(tmp_path), read_colmap(tmp_path / "sparse" / "0")):
        assert [o.name for o in back] == [o.name for o in OBSERVERS]
        for a, b in zip(OBSERVERS, back, strict=True):
            assert abs(a.fov - b.fov) < 1e-9
            assert np.abs(np.array(a.basis()) - np.array(b.basis())).max() < 1e-9
            assert (a.principal_point is None) == (b.principal_point is None)
            _assert_same_rays(a, b, 1e-9)


def test_colmap_convention_recovers_poses_and_intrinsics(tmp_path):
    names = [f"{o.name}.png" for o in OBSERVERS]
    write_colmap(tmp_path, OBSERVERS, names)
    model = _colmap_load(tmp_path)
    for obs, name in zip(OBSERVERS, names, strict=True):
        rot, t, k, w, h = model[name]
        assert (w, h) == (obs.width, obs.height)
        assert np.abs(rot @ rot.T - np.eye(3)).max() < 1e-9
        centre = -rot.T @ t
        assert np.abs(centre - obs.origin).max() < 1e-6
        for x, y in _film_points(obs):
            _, d_ref = _ray(obs, x, y)
            d = rot.T @ np.linalg.solve(k, [x, y, 1.0])  # OpenCV: K^-1 (x, y, 1)
            assert np.abs(d / np.linalg.norm(d) - d_ref).max() < 1e-6


def test_reads_colmap_by_hand(tmp_path):
    """SIMPLE_PINHOLE, identity rotation, t = (0, 0, 5): the camera at (0, 0, -5)
    looking along +z with y down (so up is -y); a blank POINTS2D line after each image."""
    (tmp_path / "cameras.txt").write_text("# c\n1 SIMPLE_PINHOLE 100 50 80 50 25\n")
    (tmp_path / "images.txt").write_text(
        "# images\n1 1 0 0 0 0 0 5 1 frames/img_001.jpg\n\n"
        "2 2 0 0 0 0 0 5 1 frames/img_002.jpg\n1.0 2.0 -1 3.0 4.0 7\n"
    )
    a, b = read_cameras(tmp_path / "images.txt")
    assert (a.name, b.name) == ("img_001", "img_002")  # unnormalised quaternion: normalised
    for obs in (a, b):
        assert np.allclose(obs.origin, (0, 0, -5))
        assert np.allclose(obs.basis(), [[1, 0, 0], [0, -1, 0], [0, 0, 1]], atol=1e-12)
        assert abs(obs.fov - math.degrees(2 * math.atan(50 / 80))) < 1e-9
        assert (obs.width, obs.height) == (100, 50) and obs.principal_point is None


COLMAP_ERRORS = [
    # (cameras.txt, images.txt, file and line, words)
    ("1 OPENCV 8 8 9 9 4 4 0.1 0 0 0\n", "", "cameras.txt:1", ["distortion", "undistorter"]),
    ("1 OPENCV_FISHEYE 8 8 9 9 4 4 0 0 0 0\n", "", "cameras.txt:1", ["not a pinhole"]),
    ("# c\n1 PINHOLE 8 8 9 9.5 4 4\n", "", "cameras.txt:2", ["square pixels"]),
    ("1 PINHOLE 8 8 9 4 4\n", "", "cameras.txt:1", ["takes 4 parameters"]),
    ("1 PINHOLE 8 8 9 9 4 4\n", "1 1 0 0 0 0 0 0 2 a.png\n\n", "images.txt:1", ["camera 2"]),
    ("1 PINHOLE 8 8 9 9 4 4\n", "1 1 0 0 x 0 0 0 1 a.png\n\n", "images.txt:1", ["numbers"]),
    ("1 PINHOLE 8 8 9 9 4 4\n", "# nothing\n", "images.txt", ["no images"]),
]


@pytest.mark.parametrize(("cameras", "images", "where", "words"), COLMAP_ERRORS)
def test_broken_colmap_model(tmp_path, cameras, images, where, words):
    (tmp_path / "cameras.txt").write_text(cameras)
    (tmp_path / "images.txt").write_text(images)
    with pytest.raises(MvptError) as info:
        read_cameras(tmp_path)
    assert info.value.source == str(tmp_path / where)
    assert "\n" not in str(info.value)
    for w in words:
        assert w in str(info.value)


def test_binary_colmap_model_says_how_to_convert(tmp_path):
    (tmp_path / "sparse" / "0").mkdir(parents=True)
    (tmp_path / "sparse" / "0" / "cameras.bin").write_bytes(b"\0")
    with pytest.raises(MvptError, match="model_converter"):
        read_cameras(tmp_path)


# ---------------------------------------------------------------------------
# Quilts
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("count", "aspect", "layout"),
    [
        (45, 1.0, (5, 9)),  # Looking Glass 16" / 32"
        (45, 16 / 9, (5, 9)),
        (48, 1.0, (8, 6)),  # Looking Glass Portrait
        (48, 0.75, (8, 6)),
        (66, 0.5625, (11, 6)),  # Looking Glass Go: the closest to square anyway
        (12, 1.0, (4, 3)),  # 4x3 and 3x4 equally far from square: more columns
        (10, 0.75, (5, 2)),
        (9, 1.0, (3, 3)),
        (7, 1.0, (7, 1)),
        (1, 1.0, (1, 1)),
    ],
)
def test_quilt_layout(count, aspect, layout):
    assert quilt_layout(count, aspect) == layout


def test_quilt_name():
    assert quilt_name("scene", 8, 6, 0.75) == "scene_qs8x6a0.75.png"
    assert quilt_name("scene", 5, 9, 1.0) == "scene_qs5x9a1.0.png"
    assert quilt_name("s", 5, 9, 16 / 9) == "s_qs5x9a1.7778.png"


def test_quilt_tiles_from_the_bottom_left(tmp_path):
    """View i in column i mod cols of row i div cols counted from the bottom."""
    views = [np.full((4, 6, 3), (i + 1) / 10, np.float32) for i in range(6)]
    views[0][0, 0] = 1.0  # a mark at view 0's top-left pixel
    path = write_quilt(tmp_path, "demo", views)
    assert path.name == "demo_qs2x3a1.5.png"  # 2x3: a 12x12 quilt (3x2: 18x8, 6x1: 36x4)
    with Image.open(path) as im:
        quilt = np.asarray(im.convert("RGB"))
    assert quilt.shape == (12, 12, 3)
    for i, v in enumerate(views):
        col, row_up = i % 2, i // 2
        top = (2 - row_up) * 4
        assert np.array_equal(quilt[top : top + 4, col * 6 : col * 6 + 6], to_srgb8(v))
    assert quilt[8, 0].tolist() == [255, 255, 255]  # view 0 bottom left, upright
    assert np.array_equal(assemble_quilt(views, 2, 3)[8:, :6], views[0])


def test_quilt_needs_one_view_size(tmp_path):
    views = [np.zeros((4, 4, 3), np.float32), np.zeros((4, 5, 3), np.float32)]
    with pytest.raises(MvptError, match="views of one size"):
        write_quilt(tmp_path, "x", views)


# ---------------------------------------------------------------------------
# Job options and the render
# ---------------------------------------------------------------------------


def test_cameras_exclude_rig_and_observers(tmp_path):
    write_nerf(tmp_path, CENTRED, _images(tmp_path, CENTRED))
    path = str(tmp_path / "transforms.json")
    with pytest.raises(MvptError, match="camera file or a rig, not both") as info:
        Job(cameras=path, rig="stereo:0.1").validate()
    assert info.value.key == "cameras"
    with pytest.raises(MvptError, match="not both"):
        Job(cameras=path, observers=list(CENTRED)).validate()
    # A flag replaces the job's own source of observers.
    job = Job(rig="stereo:0.1").with_overrides(cameras=path).validate()
    assert job.rig is None and [o.name for o in job.camera_observers()] == ["front", "high"]
    assert Job(cameras=path).with_overrides(rig="single").cameras is None


def test_job_file_cameras_and_exports(tmp_path):
    write_colmap(tmp_path / "cams", OBSERVERS, [f"{o.name}.png" for o in OBSERVERS])
    job_file = tmp_path / "job.toml"
    job_file.write_text(
        'cameras = "cams"\nexport = ["nerf", "quilt"]\nexport_split = 0.2\nresolution = "80x60"\n'
    )
    job = load_job(job_file)
    assert job.cameras == str(tmp_path / "cams") and job.export == ("nerf", "quilt")
    observers = resolve_observers(job, cameras=[])
    assert [o.name for o in observers] == [o.name for o in OBSERVERS]
    # The film resized: the same horizontal fov, the principal point where it was.
    shifted = observers[2]
    assert (shifted.width, shifted.height, shifted.fov) == (80, 60, pytest.approx(35))
    assert shifted.principal_point == pytest.approx((25.0, 40.0))
    assert Job(export="colmap, nerf,nerf").validate().export == ("colmap", "nerf")


@pytest.mark.parametrize(
    ("job", "key", "words"),
    [
        (Job(export="nerfs"), "export", ["did you mean 'nerf'"]),
        (Job(export=3), "export", ["expected names"]),
        (Job(export_split=0.1), "export_split", ["needs export nerf"]),
        (Job(export="nerf", export_split=1.0), "export_split", ["(0, 1)"]),
    ],
)
def test_export_option_errors(job, key, words):
    with pytest.raises(MvptError) as info:
        job.validate()
    assert info.value.key == key
    for w in words:
        assert w in str(info.value)


def test_camera_file_errors_name_the_camera_file(tmp_path):
    (tmp_path / "t.json").write_text(json.dumps({"camera_angle_x": 0.5, "frames": [{}]}))
    (tmp_path / "job.toml").write_text('cameras = "t.json"\n')
    with pytest.raises(MvptError) as info:
        load_job(tmp_path / "job.toml")
    assert info.value.source == str(tmp_path / "t.json")
    assert info.value.key == "frames[0].file_path"


def test_render_from_cameras_with_every_export(tmp_path):
    """The real CLI: a transforms.json in, views, transforms.json, COLMAP model and
    quilt out; the written poses are the cameras that were read."""
    cams = [
        Observer("left", (-0.3, 0, 3.9), (-0.3, 0, 0), fov=40, width=16, height=12),
        Observer("right", (0.3, 0, 3.9), (0.3, 0, 0), fov=40, width=16, height=12),
    ]
    src = tmp_path / "in"
    write_nerf(src, cams, ["left.png", "right.png"])
    out = tmp_path / "out"
    args = ["render", "--cameras", str(src / "transforms.json"), "--spp", "1", "--quiet"]
    args += ["--export", "nerf,colmap,quilt", "--export-split", "0.5", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    views = out / "views"
    assert sorted(p.name for p in views.glob("*.png")) == ["left.png", "right.png"]
    for back in (read_cameras(views), read_cameras(out)):  # transforms.json, sparse/0
        for a, b in zip(cams, back, strict=True):
            assert a.name == b.name
            _assert_same_rays(a, b, 1e-9)
    for split in ("train", "val", "test"):
        assert (views / f"transforms_{split}.json").is_file()
    with Image.open(out / "cornell-box_qs1x2a1.3333.png") as im:  # 1x2: 16x24, nearer square
        assert im.size == (16, 24)


def test_cli_refuses_cameras_with_a_rig(tmp_path):
    write_nerf(tmp_path, CENTRED, _images(tmp_path, CENTRED))
    args = ["render", "--cameras", str(tmp_path), "--rig", "stereo:0.1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2
    assert "cameras: give either a camera file or a rig, not both" in result.output
