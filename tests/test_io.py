"""Output writers: EXR round trip, sRGB previews, contact sheet, stats.json."""

import math

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from mvpt.io import (
    contact_sheet,
    read_exr,
    read_stats,
    to_srgb8,
    write_exr,
    write_png,
    write_stats,
)
from mvpt.io.contact import LABEL_H, PAD


def _image(h, w, seed=0):
    return np.random.default_rng(seed).random((h, w, 3), dtype=np.float32) * 4.0


def test_exr_round_trip_exact(tmp_path):
    img = _image(7, 11)
    img[0, 0] = [0.0, 1e-8, 1e8]
    path = write_exr(tmp_path / "a" / "b" / "view.exr", img)
    back = read_exr(path)
    assert back.dtype == np.float32 and back.shape == (7, 11, 3)
    assert np.array_equal(back, img)
    with OpenEXR.File(str(path), separate_channels=True) as f:
        assert sorted(f.channels()) == ["B", "G", "R"]
        assert f.header()["compression"] == OpenEXR.ZIP_COMPRESSION
        assert np.array_equal(f.channels()["G"].pixels, img[:, :, 1])


def test_exr_rejects_bad_shape(tmp_path):
    with pytest.raises(ValueError):
        write_exr(tmp_path / "x.exr", np.zeros((4, 4, 2), np.float32))


def test_png_size_and_mode(tmp_path):
    path = write_png(tmp_path / "sub" / "v.png", _image(5, 9))
    with Image.open(path) as im:
        assert im.size == (9, 5) and im.mode == "RGB"


def test_srgb_known_values():
    lin = np.array([[[0.0, 1.0, 0.5], [0.0031308, 2.0, -1.0]]], np.float32)
    out = to_srgb8(lin)
    assert out.dtype == np.uint8 and out.shape == (1, 2, 3)
    assert out[0, 0].tolist() == [0, 255, 188]
    # Boundary: both branches agree at 0.0031308 (12.92 * x = 0.04045 -> 10).
    assert out[0, 1].tolist() == [round(0.0031308 * 12.92 * 255), 255, 0]
    assert to_srgb8(np.full((1, 1, 3), 0.25, np.float32), exposure=1.0)[0, 0, 0] == 188


def test_srgb_non_finite_is_safe():
    lin = np.array([[[np.nan, np.inf, -np.inf]]], np.float32)
    with np.errstate(all="raise"):
        out = to_srgb8(lin)
    assert out[0, 0].tolist() == [0, 255, 0]


def test_contact_sheet_mixed_sizes(tmp_path):
    views = [("left", _image(10, 20)), ("mid", _image(30, 15)), ("right", _image(8, 8))]
    path = contact_sheet(views, tmp_path / "cs" / "contact-sheet.png", columns=2)
    with Image.open(path) as im:
        assert im.mode == "RGB"
        assert im.size == (PAD + 2 * (20 + PAD), PAD + 2 * (30 + LABEL_H + PAD))
    path = contact_sheet(views, tmp_path / "row.png", columns=3, label=False)
    with Image.open(path) as im:
        assert im.size == (PAD + 3 * (20 + PAD), PAD + 30 + PAD)
    with Image.open(contact_sheet(views, tmp_path / "auto.png")) as im:
        assert im.size == (PAD + 2 * (20 + PAD), PAD + 2 * (30 + LABEL_H + PAD))


def test_stats_round_trip_numpy(tmp_path):
    stats = {
        "method": "multiview",
        "seed": np.int64(7),
        "seconds": np.float32(1.5),
        "spp": np.array([16, 32], dtype=np.int32),
        "resolution": (64, 48),
        "ok": np.bool_(True),
        "bad": float("nan"),
        "nested": {"msamples_per_s": np.float64(12.25)},
    }
    path = write_stats(tmp_path / "d" / "stats.json", stats)
    back = read_stats(path)
    assert back == {
        "method": "multiview",
        "seed": 7,
        "seconds": 1.5,
        "spp": [16, 32],
        "resolution": [64, 48],
        "ok": True,
        "bad": None,
        "nested": {"msamples_per_s": 12.25},
    }
    assert isinstance(back["seed"], int) and not math.isnan(back["seconds"])
    assert path.read_text().startswith('{\n  "method"')


def test_adaptive_maps(tmp_path):
    from mvpt.io import write_adaptive_maps

    counts = np.arange(12, dtype=np.float64).reshape(3, 4)
    maps = {"samples": {"cam": counts}, "error": {"cam": counts / 10}}
    written = write_adaptive_maps(tmp_path / "adaptive", maps)
    assert [p.name for p in written] == ["cam-samples.png", "cam-error.exr"]
    assert Image.open(written[0]).size[0] > 4
    np.testing.assert_allclose(read_exr(written[1])[..., 0], counts / 10, rtol=1e-6)
