"""Equal-time comparison suite: "does it help on my scene?" (``mvpt compare``).

For one job, Mitsuba's own ``path`` integrator (its best sampler for the
scene), our independent method and our multi-view method render the same
observers for the same wall time; their errors against a reference give the
time-to-equal-quality speed-up of each method over Mitsuba.

Modules, one concept each:

* :mod:`~mvpt.compare.equal_time`: the equal-time driver (warm-up, then renders in
  turn, a pass of each at a time), also of ``mvpt demo`` and ``bench/``;
* :mod:`~mvpt.compare.methods`: Mitsuba's ``path`` and our methods' settings by name;
* :mod:`~mvpt.compare.reference`: the reference (rendered, cached by job hash, or given);
* :mod:`~mvpt.compare.metrics`: RMSE, relative MSE, speed-ups, the worst region;
* :mod:`~mvpt.compare.plots`: convergence and funnel plots (matplotlib PNG);
* :mod:`~mvpt.compare.summary`: ``summary.json`` and ``summary.md``;
* :mod:`~mvpt.compare.report`: the self-contained ``report.html``;
* :mod:`~mvpt.compare.runner`: :func:`compare`, which ties them together;
* :mod:`~mvpt.compare.demo`: the report of ``mvpt demo`` (``comparison.png/.md/.json``).

The submodules do not import this package's ``__init__``.
"""

from .runner import CompareOptions, compare

__all__ = ["CompareOptions", "compare"]
