"""mvpt: multi-view path tracing on Mitsuba 3 / Dr.Jit.

Render many views of one scene (stereo pairs, camera arrays, turntables,
animation frames) sharing light paths between the views that see the same
point at the same time.  See README.md for the CLI; the Python API::

    import mvpt
    job = mvpt.Job(scene="cornell-box", rig="grid:3x3:0.05", resolution=(128, 128))
    job.settings.spp = 64              # every setting: docs/options.md
    result = mvpt.render(job)          # selects the backend (llvm unless told otherwise)

Names are imported lazily so that ``import mvpt`` (and ``mvpt --help``) does
not load Mitsuba.
"""

__version__ = "0.1.0"

_LAZY = {
    "Job": ("mvpt.job", "Job"),
    "RenderSettings": ("mvpt.settings", "RenderSettings"),
    "MultiviewSettings": ("mvpt.settings", "MultiviewSettings"),
    "load_job": ("mvpt.job", "load_job"),
    "render": ("mvpt.api", "render"),
    "RenderResult": ("mvpt.api", "RenderResult"),
    "set_backend": ("mvpt.backend", "set_backend"),
    "MvptError": ("mvpt.errors", "MvptError"),
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'mvpt' has no attribute {name!r}")
