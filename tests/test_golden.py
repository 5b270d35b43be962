"""Behaviour unchanged: the same job and seed give the same images as stored.

Each case is a job file (the user-facing interface, which refactors keep)
rendered small in spp mode; ``tests/golden/NAME.npz`` holds its images as the
code rendered them when the case was added.  A deliberate change of what the
estimators compute regenerates them:

    MVPT_WRITE_GOLDEN=1 .venv/bin/pytest tests/test_golden.py

and says why in the commit message.  The tolerance absorbs the order of
parallel atomic additions in the film (a few ulps per pixel) and what another
CPU's vector width changes: on an AVX-512 machine a few pixels (under 0.4 %
of the values, at most 1 % apart) take a path that rounded the other way.
"""

import os
from pathlib import Path

import numpy as np
import pytest

import mvpt

GOLDEN = Path(__file__).parent / "golden"

CASES = {
    "box-stereo-independent": """
        scene = "cornell-box"
        rig = "stereo:0.065"
        resolution = [32, 24]
        [render]
        method = "independent"
        spp = 8
    """,
    "box-stereo-multiview": """
        scene = "cornell-box"
        rig = "stereo:0.065"
        resolution = [32, 24]
        [render]
        method = "multiview"
        spp = 8
    """,
    "box-stereo-multiview-staged": """
        scene = "cornell-box"
        rig = "stereo:0.065"
        resolution = [32, 24]
        [render]
        method = "multiview"
        spp = 8
        [render.multiview]
        fused_max_members = 0
    """,
    "glossy-grid-multiview": """
        scene = "cornell-glossy"
        rig = "grid:2x2:0.05"
        resolution = [24, 24]
        [render]
        method = "multiview"
        spp = 4
    """,
    "glossy-grid-multiview-roulettes": """
        scene = "cornell-glossy"
        rig = "grid:2x2:0.05"
        resolution = [24, 24]
        [render]
        method = "multiview"
        spp = 4
        seen_emission = 0.0
        [render.multiview]
        jacobian_selection = true
        material_selection = true
        view_patterns = true
    """,
    "box-tent-control-variate": """
        scene = "cornell-box"
        rig = "stereo:0.065"
        resolution = [24, 24]
        pixel_filter = "tent"
        [render]
        method = "multiview"
        spp = 8
        control_variate = true
    """,
    "box-grid-adaptive": """
        scene = "cornell-box"
        rig = "grid:2x2:0.05"
        resolution = [24, 24]
        [render]
        method = "multiview"
        spp = 16
        adaptive = true
    """,
    "box-adaptive-independent": """
        scene = "cornell-box"
        rig = "stereo:0.065"
        resolution = [24, 24]
        [render]
        method = "independent"
        spp = 16
        adaptive = true
        film_strata = "per-pixel"
    """,
    "cubes-frames-multiview": """
        scene = "cornell-moving-cubes"
        rig = "frames:3:24:1"
        resolution = [24, 24]
        [render]
        method = "multiview"
        spp = 8
    """,
    "cubes-frames-multiview-unmerged": """
        scene = "cornell-moving-cubes"
        rig = "frames:3:3:2"
        resolution = [24, 24]
        [render]
        method = "multiview"
        spp = 8
        [render.multiview]
        merge_coincident = false
    """,
    "cubes-eyes-frames-multiview": """
        scene = "cornell-moving-cubes"
        [render]
        method = "multiview"
        spp = 8
        [[observers]]
        name = "l0"
        origin = [-0.03, 0, 3.9]
        target = [-0.03, 0, 0]
        fov = 39.3
        width = 24
        height = 24
        t0 = 0.0
        t1 = 0.6
        [[observers]]
        name = "l1"
        origin = [-0.03, 0, 3.9]
        target = [-0.03, 0, 0]
        fov = 39.3
        width = 24
        height = 24
        t0 = 0.3
        t1 = 0.9
        [[observers]]
        name = "r0"
        origin = [0.03, 0, 3.9]
        target = [0.03, 0, 0]
        fov = 39.3
        width = 24
        height = 24
        t0 = 0.0
        t1 = 0.6
        [[observers]]
        name = "r1"
        origin = [0.03, 0, 3.9]
        target = [0.03, 0, 0]
        fov = 39.3
        width = 24
        height = 24
        t0 = 0.3
        t1 = 0.9
    """,
    "cubes-frames-independent": """
        scene = "cornell-moving-cubes"
        rig = "frames:3:24:1"
        resolution = [24, 24]
        [render]
        method = "independent"
        spp = 8
        film_strata = "off"
    """,
}

GOLDEN_SAMPLER = "multijitter"
#: At most this share of an image's values may differ by more than a few ulps
#: (rtol 1e-4), none of them by more than OUTLIER_RTOL: a path rounded the
#: other way on another CPU.  A change of the samples or the estimator moves
#: nearly every pixel.
OUTLIER_SHARE = 0.01
OUTLIER_RTOL = 0.05

#: Counts that a refactor must not change either.
COUNTS = ("paths", "contributions", "passes")


def _render(name: str, tmp_path: Path) -> mvpt.RenderResult:
    text = "\n".join(line.strip() for line in CASES[name].strip().splitlines())
    job_file = tmp_path / f"{name}.toml"
    job_file.write_text(text + "\n")
    # The sampler the images were stored with (the default until the
    # independent one took over, so that kernels do not depend on the spp).
    job = mvpt.load_job(job_file).with_overrides(sampler=GOLDEN_SAMPLER)
    return mvpt.render(job, progress=False)


def assert_same_image(actual: np.ndarray, expected: np.ndarray, name: str) -> None:
    """Equal to a few ulps but for OUTLIER_SHARE of the values, those within OUTLIER_RTOL."""
    off = ~np.isclose(actual, expected, rtol=1e-4, atol=1e-6)
    assert off.mean() <= OUTLIER_SHARE, f"{name}: {off.mean():.2%} of the values differ"
    np.testing.assert_allclose(
        actual[off], expected[off], rtol=OUTLIER_RTOL, atol=1e-6, err_msg=name
    )


def test_a_changed_estimator_is_not_the_same_image():
    """The broken twin of the tolerance: another seed's image of the same case fails."""
    stored = np.load(GOLDEN / "box-stereo-independent.npz")
    job = mvpt.Job(scene="cornell-box", rig="stereo:0.065", resolution=(32, 24))
    job = job.with_overrides(method="independent", spp=8, seed=1, sampler=GOLDEN_SAMPLER)
    result = mvpt.render(job, progress=False)
    with pytest.raises(AssertionError):
        assert_same_image(result.images["cam-left"], stored["image/cam-left"], "cam-left")


@pytest.mark.parametrize("name", sorted(CASES))
def test_same_images_as_stored(name, tmp_path):
    result = _render(name, tmp_path)
    path = GOLDEN / f"{name}.npz"
    counts = {k: result.stats[k] for k in COUNTS if k in result.stats}
    if os.environ.get("MVPT_WRITE_GOLDEN") == "1":
        GOLDEN.mkdir(exist_ok=True)
        arrays = {f"image/{n}": img.astype(np.float32) for n, img in result.images.items()}
        arrays.update({f"count/{k}": np.array(v) for k, v in counts.items()})
        np.savez_compressed(path, **arrays)
        pytest.skip(f"wrote {path.name}")
    stored = np.load(path)
    names = sorted(k.removeprefix("image/") for k in stored.files if k.startswith("image/"))
    assert sorted(result.images) == names
    for n in names:
        expected = stored[f"image/{n}"]
        assert expected.mean() > 0, n
        assert_same_image(result.images[n], expected, n)
    for k in (f.removeprefix("count/") for f in stored.files if f.startswith("count/")):
        assert counts[k] == stored[f"count/{k}"], k
