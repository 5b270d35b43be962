"""One accumulation buffer for every pixel of every observer.

The films of all observers are concatenated into one flat buffer (pixel
``p`` of observer ``k`` at ``offset_k + p``) so that a wavefront mixing
observers splats with one scatter; each slot holds 4 floats, the RGB sum and
the weight sum C below, so that a splat is one packet scatter (Dr.Jit turns
the 4 contiguous additions into one, with ReduceMode.Expand on LLVM).
Contributions are *density-normalised*: each splatted value is ``f / D``
with ``D`` the sample density per pixel area, expressed in units of one
sample per pixel per pass.  The image is the sum divided by the number of
passes' worth of samples recorded with :meth:`Film.add_samples` (for the
independent method: the spp), never by a sum of weights (a ratio estimator
would be biased at edges; docs/derivations.md).

Each splat also adds its weight W (the value per unit radiance, f / D with f
= 1, times the filter weight) to a weight sum C, kept per 2 x 2 sub-pixel bin
(box filter; per pixel for the other filters and for films too large for the
bins).  For any unbiased estimator E[C_bin] = n x the bin's area (the MIS
weights of all techniques sum to one; the filter integrates to one).
:func:`combine_halves` uses it as a control variate: half A's image is
``S_A - sum_bins beta_B (C_A - E[C_A])`` with beta_B the mean radiance S / C of
the independent half B in that bin, and vice versa.  That removes the noise
in how many shared samples a pixel receives (docs/derivations.md, "The
weight-sum control variate") and stays exactly unbiased.

Pixel filters (:mod:`mvpt.filters`): box (each film point belongs to exactly
one pixel), tent (radius one pixel) and Mitsuba's gaussian (radius 4
stddev): a contribution at film point x adds f(x - c_q) * value to each pixel
q whose centre c_q lies within the radius.  Native film points of such an
observer are drawn as c_p + an offset from the filter's own density, so
their density at x is n * cover(x) (1 for the box); every estimator divides
by it (:meth:`Film.coverage`).  This keeps the filtered pixel integrals
unbiased up to the image border.
"""

from __future__ import annotations

from contextlib import contextmanager

import drjit as dr
import mitsuba as mi
import numpy as np

from .arrays import jit_array
from .camera import CameraArray

#: Largest film copy set (bytes, all threads together) for expanded splats
#: (beyond it, atomics: very large films would take hundreds of MB more).
EXPAND_BUDGET_BYTES = 256 << 20
#: Sub-pixel bins per pixel (2 x 2) of the box-filter accumulators, for the
#: control variate (combine_halves); one bin where the two half films would
#: take more than SUB_BIN_BUDGET_BYTES.  The bins make splats dearer (each
#: expanded splat kernel zeroes and adds up per-thread film copies 4x larger):
#: worth it for moderate films (less error at lights' borders), a wash at
#: equal time for large ones.
SUB_SIDE = 2
SUB_BINS = SUB_SIDE * SUB_SIDE
SUB_BIN_BUDGET_BYTES = 128 << 20
#: Floats per accumulator slot: S (RGB) and C.
SLOT_FLOATS = 4
#: Filters reaching at most this many pixels per axis splat in unrolled code
#: (the tent: 2 x 2), wider ones in a loop over their pixels.
UNROLLED_TAPS = 2


#: Expanded splats pay for zeroing and adding up whole film copies in every
#: kernel; atomics pay per splat.  Expand only where a scatter has at least
#: slots / EXPAND_MIN_SLOTS_PER_LANE lanes (small scatters, such as the motion
#: steps of small films, are cheaper with atomics).
EXPAND_MIN_SLOTS_PER_LANE = 16
#: Nor where one film copy is larger than EXPAND_MAX_COPY_BYTES.  In the
#: multi-view splat kernels (millions of pair lanes each) the copies win over
#: atomics wherever they fit, 100 views at 256 x 256 included (docs/benchmarks.md).
EXPAND_MAX_COPY_BYTES = 128 << 20


def _sum_bins(x: np.ndarray) -> np.ndarray:
    """Sum over axis 1 (the bins) of a (pixels, bins[, 3]) array.

    ``np.einsum``, not ``x.sum(axis=1)``: in a process that has converted a
    Dr.Jit array to NumPy, NumPy's reductions over a middle axis become several
    times slower (the adaptive sampler's error estimate runs them every pass).
    The cause is not understood; the sum is the same.
    """
    return np.einsum("pb...->p...", x)


def _reduce_mode(slots: int, floats: int, lanes: int) -> dr.ReduceMode:
    """How splats of ``lanes`` lanes add into a film of ``slots`` slots and
    ``floats`` floats (3 or 4 per slot).  On the LLVM backend, atomic
    additions are slower than ``Expand`` (one private film copy per thread,
    added up once per kernel) as long as the copies are small enough to keep
    and the scatter is large enough to pay for them."""
    if dr.backend_v(mi.Float) == dr.JitBackend.LLVM:
        threads = max(1, dr.thread_count())
        large = lanes * EXPAND_MIN_SLOTS_PER_LANE >= slots
        small_copy = 4 * floats <= EXPAND_MAX_COPY_BYTES
        if large and small_copy and 4 * floats * threads <= EXPAND_BUDGET_BYTES:
            return dr.ReduceMode.Expand
    return dr.ReduceMode.Auto


class Film:
    def __init__(self, cameras: CameraArray, sub_bins: bool = True, weights: bool = True):
        self.cameras = cameras
        self.pixel_total = cameras.pixel_total
        #: Accumulator bins per pixel: 2 x 2 sub-pixel bins (box filter), or 1
        #: (asked for, or over SUB_BIN_BUDGET_BYTES).
        small = 2 * 16 * SUB_BINS * self.pixel_total <= SUB_BIN_BUDGET_BYTES
        self.bins = SUB_BINS if sub_bins and small else 1
        self.slots = self.pixel_total * self.bins
        #: Per bin: the sums of the splatted values S (RGB) and of their weights
        #: W (the control variates' C), 4 floats: this pass's in ``acc``, the
        #: passes' before it in ``settled`` (:meth:`add_samples`).
        self.acc = dr.zeros(mi.Float, SLOT_FLOATS * self.slots)
        self.settled = dr.zeros(mi.Float, SLOT_FLOATS * self.slots)
        #: Whether anyone reads C (Renderer.make_films); it is added either way
        #: (the fourth float of the slot's one packet scatter).
        self.has_weights = weights
        self.nonfinite = dr.zeros(mi.UInt32, 1)
        #: Samples per pixel recorded so far (the divisor of the image).
        self.spp = 0.0
        #: Splats per lane in the kernel being traced (repeated_splats).
        self.splats_per_lane = 1

    @contextmanager
    def repeated_splats(self, n: int):
        """Kernels traced inside splat about ``n`` times per lane (the fused
        layout's member loop): their scatter mode is chosen for that many."""
        before, self.splats_per_lane = self.splats_per_lane, n
        try:
            yield
        finally:
            self.splats_per_lane = before

    @property
    def arrays(self) -> tuple:
        """The Dr.Jit arrays a splat writes (sums S and C, non-finite count)."""
        return self.acc, self.nonfinite

    def pixel_index(self, k: mi.UInt32, film: mi.Point2f) -> tuple[mi.UInt32, mi.Bool]:
        """Global pixel index of film position ``film`` of observer k (box filter)."""
        w, h, offset, _ = self.cameras.film_params(k)
        x = mi.UInt32(dr.clip(mi.Int32(dr.floor(film.x)), 0, mi.Int32(w) - 1))
        y = mi.UInt32(dr.clip(mi.Int32(dr.floor(film.y)), 0, mi.Int32(h) - 1))
        inside = (film.x >= 0) & (film.y >= 0) & (film.x < mi.Float(w)) & (film.y < mi.Float(h))
        return offset + y * w + x, inside

    def pixel_value(self, values: mi.Float, k: mi.UInt32, film: mi.Point2f, active=True):
        """``values`` (one per global pixel) at film position ``film`` of observer k: the
        value of the pixel it lies in, 0 off the film."""
        index, inside = self.pixel_index(k, film)
        active = mi.Bool(active) & inside
        return dr.select(active, dr.gather(mi.Float, values, index, active), 0.0)

    def coverage(self, k: mi.UInt32, film: mi.Point2f) -> mi.Float | float:
        """Native film-sample density at ``film`` per sample per pixel: 1 (box) or cover(x)."""
        cams = self.cameras
        if not cams.filters.any:
            return 1.0
        w, h, _, code = cams.film_params(k)
        f = cams.lane_filter(k, code)
        cover = f.cover1(film.x, mi.Float(w)) * f.cover1(film.y, mi.Float(h))
        return dr.select(code != 0, cover, 1.0)

    def sub_bin(self, film: mi.Point2f) -> mi.UInt32 | int:
        """Which 2 x 2 sub-pixel bin of its pixel the film point lies in (0 with one bin)."""
        if self.bins == 1:
            return 0
        side = SUB_SIDE
        bx = dr.clip(mi.Int32(side * (film.x - dr.floor(film.x))), 0, side - 1)
        by = dr.clip(mi.Int32(side * (film.y - dr.floor(film.y))), 0, side - 1)
        return mi.UInt32(side * by + bx)

    def _add(self, index, value: mi.Spectrum, weight: mi.Float, active, bin=0) -> None:
        index = index * self.bins + bin if self.bins > 1 else index
        lanes = dr.width(index) * self.splats_per_lane
        mode = _reduce_mode(self.slots, self.slots * SLOT_FLOATS, lanes)
        slot = mi.Vector4f(value.x, value.y, value.z, weight)
        dr.scatter_add(self.acc, slot, index, active, mode=mode)

    def splat(
        self, k: mi.UInt32, film: mi.Point2f, radiance: mi.Spectrum, weight, active=True,
        tap_map: mi.Float | None = None, point_density: mi.Float | None = None,
    ) -> None:  # fmt: skip
        """Add ``weight * radiance`` at ``film`` of observer k (and ``weight`` to C).

        ``weight`` is the estimator's factor per unit radiance: the MIS weight
        over the sample density (1 / D for a native sample of the independent
        method).  Non-finite values never reach the film: they are counted and
        dropped.  ``tap_map`` (per global pixel, a wider filter's points per
        pixel, equal within the filter's reach of the film's edge): each pixel q
        a splat reaches takes m_q / m_p more, p the pixel of x.  ``point_density``
        (per global pixel, static passes with extra paths, mvpt.integrators.unshared):
        the weight is divided by the one of the pixel of x (1 off the film).
        """
        active = mi.Bool(active)
        weight = mi.Float(weight)
        value = radiance * weight
        finite = dr.isfinite(value.x) & dr.isfinite(value.y) & dr.isfinite(value.z)
        dr.scatter_add(self.nonfinite, mi.UInt32(1), mi.UInt32(0), active & ~finite)
        active &= finite
        cams = self.cameras
        w, h, offset, code = cams.film_params(k)
        wide = (code != 0) if cams.filters.any else mi.Bool(False)
        index, inside = self.pixel_index(k, film)
        if point_density is not None:
            d = dr.select(inside, dr.gather(mi.Float, point_density, index, active & inside), 1.0)
            value, weight = value / d, weight / d
        self._add(index, value, weight, active & inside & ~wide, self.sub_bin(film))
        if not cams.filters.any:
            return
        # Wider filters: the pixels whose centres lie within the radius of x.
        f = cams.lane_filter(k, code)
        if tap_map is not None:
            source = dr.select(active & wide, dr.gather(mi.Float, tap_map, index, active), 1.0)
            value, weight = value / source, weight / source
        if cams.filters.cut:  # without sample_border, film points off the film count for nothing
            active &= ~f.cut | inside
        active &= wide

        def add(qx, wx, qy, wy):
            ok = active & (qx >= 0) & (qy >= 0) & (qx < mi.Int32(w)) & (qy < mi.Int32(h))
            q = offset + mi.UInt32(dr.maximum(qy, 0)) * w + mi.UInt32(dr.maximum(qx, 0))
            tap = wx * wy
            if tap_map is not None:
                tap = tap * dr.gather(mi.Float, tap_map, q, ok)
            self._add(q, value * tap, weight * tap, ok)

        taps = cams.filters.taps
        if taps <= UNROLLED_TAPS:
            ys = f.footprint(film.y, h)
            for qx, wx in f.footprint(film.x, w):
                for qy, wy in ys:
                    add(qx, wx, qy, wy)
            return
        # A symbolic loop over the taps x taps pixels: the kernels keep one copy
        # of its body (unrolled, a gaussian's 16 per splat made compiling slow).
        # The 2 x taps weights f1 are computed once, before it; the body picks them.
        x0, y0 = f.first_tap(film.x), f.first_tap(film.y)
        wxs = [f.tap_weight(film.x, x0 + i, w) for i in range(taps)]
        wys = [f.tap_weight(film.y, y0 + i, h) for i in range(taps)]

        def pick(weights, i):
            out = weights[0]
            for j in range(1, taps):
                out = dr.select(i == j, weights[j], out)
            return out

        def body(t):
            i, j = t % taps, t // taps
            add(x0 + mi.Int32(i), pick(wxs, i), y0 + mi.Int32(j), pick(wys, j))
            return (t + 1,)

        dr.while_loop(state=(mi.UInt32(0),), cond=lambda t: t < taps * taps, body=body)

    def add_samples(self, spp: float) -> None:
        """The end of a pass of ``spp``: its sums join the settled ones and ``acc``
        starts again from 0.  So a float32 sum never grows to many thousand
        times the values added to it, where each addition's rounding (half a
        unit in the last place of the sum) would bias it: summed in one, a
        light's pixels of a 33,000-spp reference came out 0.2 % too red."""
        self.spp += spp
        self.settled = self.settled + self.acc
        self.acc = dr.zeros(mi.Float, dr.width(self.acc))
        dr.eval(self.settled, self.acc)

    # -- pass sums (mvpt.integrators.sums) ----------------------------------------
    def sums(self) -> tuple[dict, dict]:
        """Host copies of the running sums: (arrays S, C, non-finite count; counters n)."""
        acc = self._host_acc()
        weights = np.ascontiguousarray(acc[:, 3]) if self.has_weights else np.zeros(1, np.float32)
        arrays = {
            "data": np.ascontiguousarray(acc[:, :3]).ravel(),
            "weights": weights,
            "nonfinite": np.array(self.nonfinite, dtype=np.uint32),
        }
        return arrays, {"spp": self.spp}

    def add_sums(self, arrays: dict, counters: dict) -> None:
        """Add sums of :meth:`sums`'s layout into the accumulators (0 + x is x: exact)."""
        acc = np.zeros((self.slots, SLOT_FLOATS), dtype=np.float32)
        acc[:, :3] = arrays["data"].reshape(self.slots, 3)
        if self.has_weights:
            acc[:, 3] = arrays["weights"]
        self.settled = self.settled + jit_array(mi.Float, acc.ravel())
        self.nonfinite = self.nonfinite + jit_array(mi.UInt32, arrays["nonfinite"])
        dr.eval(self.settled, *self.arrays)
        self.spp += counters["spp"]

    def zero(self) -> None:
        """Every sum back to 0 (a film of the same layout)."""
        self.acc = dr.zeros(mi.Float, dr.width(self.acc))
        self.settled = dr.zeros(mi.Float, dr.width(self.acc))
        self.nonfinite = dr.zeros(mi.UInt32, 1)
        self.spp = 0.0

    def nonfinite_count(self) -> int:
        return int(self.nonfinite[0])

    def _host_acc(self) -> np.ndarray:
        """S and C per bin, a float32 host copy, (slots, 4)."""
        total = self.settled + self.acc
        return np.array(total, dtype=np.float32).reshape(self.slots, SLOT_FLOATS)

    def _host_split(self) -> tuple[np.ndarray, np.ndarray]:
        """(S per bin, (pixels, bins, 3); C per bin, (pixels, bins)), float32,
        from one host copy."""
        acc = self._host_acc()
        data = acc[:, :3].reshape(self.pixel_total, self.bins, 3)
        return data, np.ascontiguousarray(acc[:, 3]).reshape(self.pixel_total, self.bins)

    def _host_data(self) -> np.ndarray:
        """S per bin, a float32 host copy, (pixels, bins, 3)."""
        return self._host_split()[0]

    def _host_weights(self) -> np.ndarray:
        """C per bin, a float32 host copy, (pixels, bins)."""
        return self._host_split()[1]

    def _divisor(self) -> np.float32:
        return np.float32(self.spp if self.spp > 0 else np.inf)

    def bin_sums(self) -> tuple[np.ndarray, np.ndarray]:
        """(S, C) per bin divided by n, shapes (pixels, bins, 3) and (pixels, bins);
        zeros while n = 0."""
        data, weight = self._host_split()
        data /= self._divisor()
        weight /= self._divisor()
        return data, weight

    def pixel_sums(self, host_data: np.ndarray | None = None) -> np.ndarray:
        """S per pixel (not divided), float32, (pixels, 3); from ``host_data``
        (:meth:`_host_data`) where the caller has that copy."""
        data = self._host_data() if host_data is None else host_data
        return data[:, 0, :] if self.bins == 1 else _sum_bins(data)

    def pixel_weights(self, host_weights: np.ndarray | None = None) -> np.ndarray:
        """C per pixel divided by n (about 1), float32, (pixels,); from
        ``host_weights`` (:meth:`_host_weights`) where the caller has that copy."""
        w = self._host_weights() if host_weights is None else host_weights
        return _sum_bins(w) / self._divisor()

    def bin_shares(self) -> np.ndarray:
        """E[C] / n per bin, (pixels, bins): the bin's share of the pixel's
        filter integral: 1 / bins for box observers; the other filters' splats
        all go to bin 0 of their pixels, so (1, 0, ..., 0) there."""
        shares = np.full((self.pixel_total, self.bins), 1.0 / self.bins, dtype=np.float32)
        for obs, off in zip(self.cameras.observers, self.cameras.pixel_offsets_host, strict=True):
            if obs.pixel_filter != "box" and self.bins > 1:
                rows = slice(int(off), int(off) + obs.width * obs.height)
                shares[rows] = 0.0
                shares[rows, 0] = 1.0
        return shares

    def images(self) -> dict[str, np.ndarray]:
        """Per observer: linear RGB, float32, shape (height, width, 3) (plain estimate)."""
        image = self.pixel_sums()
        if self.spp > 0:
            image /= np.float32(self.spp)
        return self.cameras.split_pixels(image)


def _mean_radiance(s: np.ndarray, c: np.ndarray) -> np.ndarray:
    """S / C per bin, (pixels, bins, 3); the pixel's S / C where a bin has no
    weight, 0 where the pixel has none."""
    pixel_c = _sum_bins(c)
    pixel = np.divide(
        _sum_bins(s),
        pixel_c[:, None],
        out=np.zeros(s.shape[::2], s.dtype),
        where=pixel_c[:, None] > 0,
    )
    per_bin = np.divide(s, c[..., None], out=np.zeros_like(s), where=c[..., None] > 0)
    return np.where(c[..., None] > 0, per_bin, pixel[:, None, :])


def combine_halves(
    a: Film, b: Film, control_variate: bool, fixed_beta: tuple | None = None
) -> tuple[dict, dict, dict]:
    """The image of two independent half films (even and odd passes), a summary
    of the weight sums and the weight sums themselves (C / n per pixel, per
    observer: about 1 for an unbiased estimator).

    Plain: ``(S_a + S_b) / (n_a + n_b)``.  With the control variate, half a's
    pixel estimate x_a = S_a / n_a is corrected, bin by bin, with its weight-sum
    deviations c_a,i = C_a,i / n_a - e_i (e_i = E[C_i] / n: 1/4 for a 2 x 2
    sub-pixel bin) times the *other* half's mean radiance in that bin,
    beta_b,i = S_b,i / C_b,i (the pixel's S_b / C_b where bin i got nothing):

        y_a = x_a - sum_i beta_b,i c_a,i      (y_b likewise)
        image = (n_a y_a + n_b y_b) / (n_a + n_b)

    Since the halves are independent, E[beta_b,i c_a,i] = E[beta_b,i] E[c_a,i] = 0:
    unbiased, whatever function of half b beta is.  Where the radiance is
    about constant over a bin, beta is that radiance (a weighted mean has no
    count noise) and the term cancels the noise in how many samples landed
    there.  Needs both halves.

    Without it, ``fixed_beta`` = (rows, beta), a beta fixed by the scene and the cameras
    for some pixels (mvpt.integrators.emitter_cv: the emitted radiance inside
    a light), corrects the plain image the same way with both halves' weight
    sums: image -= sum_i beta_i (C_i / n - e_i), unbiased as E[C_i / n] = e_i.
    """
    n = a.spp + b.spp
    applied = control_variate and a.spp > 0 and b.spp > 0
    if applied:
        sa, ca = a.bin_sums()
        sb, cb = b.bin_sums()
        shares = a.bin_shares()
        xa = _sum_bins(sa) - np.einsum("pic,pi->pc", _mean_radiance(sb, cb), ca - shares)
        xb = _sum_bins(sb) - np.einsum("pic,pi->pc", _mean_radiance(sa, ca), cb - shares)
        del sa, sb
        xa *= np.float32(a.spp / n)
        xa += np.float32(b.spp / n) * xb
        image = xa
        pixel_sums = [(_sum_bins(ca), a.spp), (_sum_bins(cb), b.spp)]
    else:
        # The plain estimate: sum of both halves over their samples (lean: the
        # largest films are 16.7M pixels).
        # (One host copy of each half for its S and C, one half at a time.)
        data, weights_a = a._host_split()
        image = a.pixel_sums(data)
        data, weights_b = b._host_split()
        image += b.pixel_sums(data)
        del data
        if n > 0:
            image /= np.float32(n)
        halves = ((a, weights_a), (b, weights_b))
        weights = [(h, w) for h, w in halves if h.spp > 0 and h.has_weights]
        if fixed_beta is not None and n > 0:
            rows, beta = fixed_beta
            assert beta.shape[1] == a.bins, "fixed beta for another bin layout"
            c = sum(w[rows] for _, w in weights) / np.float32(n) - a.bin_shares()[rows]
            image[rows] -= np.einsum("pic,pi->pc", beta, c)
        pixel_sums = [(h.pixel_weights(w), h.spp) for h, w in weights]
    # Pixel weight sums C / n (about 1) and their spread.
    dev = np.concatenate([c - 1.0 for c, _ in pixel_sums]) if pixel_sums else np.zeros(0)
    weight_sums = sum(c * m for c, m in pixel_sums) / n if pixel_sums else np.zeros(a.pixel_total)
    info = {
        "applied": bool(applied),
        "emitter_pixels": 0 if applied or fixed_beta is None else int(len(fixed_beta[0])),
        "sub_pixel_bins": a.bins,
        # RMS over pixels of C / n - 1: the noise in the weight sums (0 for the
        # independent method with the box filter).
        "weight_sum_rms_deviation": float(np.sqrt(np.mean(dev**2))) if dev.size else None,
    }
    views = a.cameras.split_pixels
    weight_views = {k: v[..., 0] for k, v in views(weight_sums[:, None]).items()}
    return views(image), info, weight_views
