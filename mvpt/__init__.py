"""mvpt: multi-view path tracing on Mitsuba 3 / Dr.Jit.

Render many views of one scene (stereo pairs, camera arrays, turntables,
animation frames) sharing light paths between the views that see the same
point at the same time.  See README.md for the CLI; the Python API::

    import mvpt
    job = mvpt.Job(scene="cornell-box", rig="grid:3x3:0.05", resolution=(128, 128))
    result = mvpt.render(job)
"""

__version__ = "0.1.0"
