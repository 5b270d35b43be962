"""docs/options.md, the reference of every option, generated from the declarations.

Regenerate it after changing a declaration (mvpt.settings, mvpt.job.Job)::

    python -m mvpt.options_doc
"""

from __future__ import annotations

import sys
from pathlib import Path

from .job import Job
from .settings import MultiviewSettings, RenderSettings, Spec, specs

DOC = Path(__file__).resolve().parent.parent / "docs" / "options.md"

_SECTIONS = (
    ("Top level", "", Job),
    ("`[render]`", "render.", RenderSettings),
    ("`[render.multiview]`", "render.multiview.", MultiviewSettings),
)
_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string"}
#: The Job options read by their own parsers (mvpt.job.parse_resolution, parse_target).
_PARSED = {
    "resolution": "WxH or [W, H]",
    "target": "X,Y,Z or [x, y, z]",
    "export": "array of names, or comma-separated",
}


def _flag(spec: Spec) -> str:
    o = spec.option
    if not o.cli:
        return ""
    names = [o.short] if o.short else []
    names.append(spec.flag)
    if spec.kind is bool and o.negatable:
        names.append("--no-" + spec.flag[2:])
    return ", ".join(f"`{n}`" for n in names)


def _values(spec: Spec) -> str:
    o = spec.option
    if o.choices:
        return ", ".join(f"`{c}`" for c in o.choices)
    bounds = []
    if o.min is not None:
        bounds.append(f">= {o.min:g}")
    if o.above is not None:
        bounds.append(f"> {o.above:g}")
    return ", ".join(bounds)


def _row(spec: Spec, prefix: str) -> str:
    key = f"`{prefix}{spec.name}`" if spec.option.toml else "(flag only)"
    kind = _TYPES.get(spec.kind, _PARSED.get(spec.name, "table"))
    default = spec.default_text or ""
    cells = (key, _flag(spec), kind, default, _values(spec), spec.option.help)
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def options_table() -> str:
    """The text of docs/options.md."""
    lines = [
        "# Options",
        "",
        "Every option of a job file and its `mvpt render` flag (`mvpt compare` takes the",
        "scene, rig, target, resolution, max-depth, seed and quiet ones too).  Generated from the",
        "declarations in `mvpt/settings.py` and `mvpt/job.py` by `python -m mvpt.options_doc`;",
        "do not edit by hand.",
    ]
    for title, prefix, cls in _SECTIONS:
        rows = [_row(s, prefix) for s in specs(cls) if not _is_table(s)]
        lines += [
            "",
            f"## {title}",
            "",
            "| job file key | flag | type | default | values | what it does |",
            "|---|---|---|---|---|---|",
            *rows,
        ]
    return "\n".join(lines) + "\n"


def _is_table(spec: Spec) -> bool:
    return spec.kind is MultiviewSettings


def main() -> None:
    DOC.write_text(options_table())
    print(f"wrote {DOC}", file=sys.stderr)


if __name__ == "__main__":
    main()
