"""``report.html``: one self-contained page (images as base64 PNG, inline CSS and JS).

Per view: a comparison slider (``<input type=range>``; left of the split the
chosen method, right of it the reference; a "flip" button toggles between all
method and all reference), a 4x nearest-neighbour crop of each method and the
reference around the region with the largest error, and the view's error
table.  Then the overall table, the plots and the multi-view statistics.

Where the methods were also denoised, a "denoised" checkbox shows every
method's denoised views instead (the reference stays as it is).

The URL hash sets the controls on load (``report.html#slider=25&method=path&denoised=1``);
after each update every comparison writes ``data-slider``, ``data-method``,
``data-clip-px`` (the rendered width of the method's part, in CSS pixels) and
``data-denoised``, and ``<body>`` gets ``data-ready="1"``: a headless browser's ``--dump-dom`` shows
what the slider did.
"""

from __future__ import annotations

import base64
import io
from html import escape
from pathlib import Path

import numpy as np
from PIL import Image

from ..io import to_srgb8
from . import metrics

#: Views narrower than this are shown enlarged (nearest neighbour) to about this width.
DISPLAY_WIDTH = 320
ZOOM = 4

CSS = """
body{font:14px/1.4 system-ui,sans-serif;margin:24px;background:#fafafa;color:#222}
table{border-collapse:collapse;margin:8px 0 16px}td,th{border:1px solid #ccc;padding:3px 8px;
text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}
.stage{position:relative;overflow:hidden;background:#000;margin:6px 0}
.stage img{display:block;image-rendering:pixelated}
.over{position:absolute;left:0;top:0;height:100%;overflow:hidden;border-right:2px solid #ff0}
.box{position:absolute;border:1px solid #f0f;pointer-events:none}
.tag{position:absolute;top:4px;background:rgba(0,0,0,.6);color:#fff;font-size:11px;
padding:1px 4px}.tag.left{left:4px}.tag.right{right:4px}
.controls input[type=range]{width:240px;vertical-align:middle}
.crops{display:flex;flex-wrap:wrap;gap:8px}.crops figure{margin:0}
.crops img{image-rendering:pixelated;display:block}figcaption{font-size:11px}
section.view{border-top:1px solid #ddd;padding-top:8px;margin-top:16px}
"""

JS = """
(function(){
  var cmps = Array.prototype.slice.call(document.querySelectorAll('.cmp'));
  function update(c){
    var r = c.querySelector('input.slider'), over = c.querySelector('.over');
    var sel = c.querySelector('select'), dn = c.querySelector('input.denoised');
    var kind = dn && dn.checked ? 'denoised' : 'noisy';
    over.style.width = r.value + '%';
    c.querySelector('.val').textContent = r.value + '%';
    over.querySelectorAll('img').forEach(function(i){
      var shown = i.getAttribute('data-method') === sel.value
        && i.getAttribute('data-kind') === kind;
      i.style.display = shown ? 'block' : 'none';
    });
    c.querySelector('.tag.left').textContent =
      sel.options[sel.selectedIndex].text + (kind === 'denoised' ? ', denoised' : '');
    c.setAttribute('data-slider', r.value);
    c.setAttribute('data-method', sel.value);
    c.setAttribute('data-clip-px', String(Math.round(over.getBoundingClientRect().width)));
    c.setAttribute('data-denoised', kind === 'denoised' ? '1' : '0');
  }
  function fromHash(){
    var p = new URLSearchParams(location.hash.replace(/^#/, ''));
    cmps.forEach(function(c){
      if (p.has('slider')) c.querySelector('input.slider').value = p.get('slider');
      var sel = c.querySelector('select');
      if (p.has('method') && sel.querySelector('option[value="' + p.get('method') + '"]'))
        sel.value = p.get('method');
      var dn = c.querySelector('input.denoised');
      if (dn && p.has('denoised')) dn.checked = p.get('denoised') === '1';
      update(c);
    });
    document.body.setAttribute('data-ready', '1');
  }
  cmps.forEach(function(c){
    var r = c.querySelector('input.slider');
    r.addEventListener('input', function(){ update(c); });
    c.querySelector('select').addEventListener('change', function(){ update(c); });
    var dn = c.querySelector('input.denoised');
    if (dn) dn.addEventListener('change', function(){ update(c); });
    c.querySelector('button.flip').addEventListener('click', function(){
      r.value = Number(r.value) > 50 ? 0 : 100; update(c);
    });
  });
  window.addEventListener('hashchange', fromHash);
  fromHash();
})();
"""


def png_uri(rgb8: np.ndarray) -> str:
    buf = io.BytesIO()
    Image.fromarray(rgb8).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def file_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _view(s: dict, o, images: dict, ref: np.ndarray, denoised: dict | None = None) -> str:
    methods = s["methods"]
    scale = max(1, DISPLAY_WIDTH // o.width) if o.width < DISPLAY_WIDTH else 1
    dw, dh = o.width * scale, o.height * scale
    size = metrics.crop_size(o.width, o.height)
    x, y = metrics.worst_region([images[k][o.name] - ref for k in methods], ref, size)
    options = "".join(
        f'<option value="{k}">{escape(v["label"])}</option>' for k, v in methods.items()
    )
    kinds = {"noisy": images, **({"denoised": denoised} if denoised else {})}
    layers = "".join(
        f'<img data-method="{k}" data-kind="{kind}" width="{dw}" height="{dh}"'
        f' src="{png_uri(to_srgb8(imgs[k][o.name]))}" alt="{escape(v["label"])}">'
        for kind, imgs in kinds.items()
        for k, v in methods.items()
    )
    toggle = ' <label><input class="denoised" type="checkbox"> denoised</label>' if denoised else ""
    box = f"left:{x * scale}px;top:{y * scale}px;width:{size * scale}px;height:{size * scale}px"
    zoom = max(ZOOM, 96 // size)
    crops = []
    for label, img in [
        *((v["label"], images[k][o.name]) for k, v in methods.items()),
        *((f"{v['label']}, denoised", denoised[k][o.name]) for k, v in methods.items() if denoised),
        ("reference", ref),
    ]:
        c = to_srgb8(img[y : y + size, x : x + size])
        c = np.repeat(np.repeat(c, zoom, axis=0), zoom, axis=1)
        crops.append(
            f'<figure><img src="{png_uri(c)}" alt="crop">'
            f"<figcaption>{escape(label)}</figcaption></figure>"
        )
    rows = [
        [
            v["label"],
            f"{v['per_view'][o.name]['spp']:.0f}",
            f"{v['per_view'][o.name]['rmse']:.4g}",
            f"{v['per_view'][o.name]['relmse']:.4g}",
            f"{v['per_view'][o.name]['speedup']:.2f}",
            f"{v['per_view'][o.name]['speedup_relmse']:.2f}",
        ]
        for v in methods.values()
    ]
    table = _table(["method", "spp", "RMSE", "relMSE", "speed-up (MSE)", "speed-up (relMSE)"], rows)
    return f"""<section class="view" id="view-{escape(o.name)}"><h3>{escape(o.name)}</h3>
<div class="cmp" data-view="{escape(o.name)}"><div class="controls"><label>method
<select>{options}</select></label> <input class="slider" type="range" min="0" max="100" value="50"
aria-label="split"> <span class="val">50%</span> <button class="flip" type="button">flip</button>
{toggle}<span>| method left of the line, reference right</span></div>
<div class="stage" style="width:{dw}px;height:{dh}px"><img class="ref" width="{dw}" height="{dh}"
src="{png_uri(to_srgb8(ref))}" alt="reference"><div class="over" style="width:50%">{layers}</div>
<div class="box" style="{box}"></div><span class="tag left"></span>
<span class="tag right">reference</span></div></div>
<p>Zoom ({zoom}x nearest neighbour) of the {size}x{size} region with the largest error,
at ({x}, {y}):</p>
<div class="crops">{"".join(crops)}</div>{table}</section>"""


def _stats(s: dict) -> str:
    mv = s["methods"].get("multiview", {}).get("stats", {})
    if not mv:
        return ""
    from .plots import FUNNEL

    first = mv.get(FUNNEL[0]) or 1
    funnel = [
        [k.replace("_", " "), f"{mv[k]:,.0f}", f"{100 * mv[k] / first:.1f} %"]
        for k in FUNNEL
        if k in mv
    ]
    out = "<h2>Multi-view statistics (the S-second render)</h2>"
    out += _table(["funnel stage", "count", "of candidates"], funnel)
    if "contributions_per_path" in mv:
        out += f"<p>Contributions per path: {mv['contributions_per_path']:.3f}</p>"
    split = mv.get("seconds_split") or {}
    if split:
        total = sum(split.values()) or 1.0
        rows = [[k, f"{t:.3f}", f"{100 * t / total:.1f} %"] for k, t in split.items()]
        out += "<p>Overhead split (seconds per stage):</p>" + _table(
            ["stage", "seconds", "share"], rows
        )
    return out


def _denoised_table(s: dict) -> str:
    rows = [
        [v["label"], f"{d['rmse']:.4g}", f"{d['relmse']:.4g}", f"{d['mse_ratio']:.2f}",
         metrics.optional_text(v.get("flip"), ".4f"), metrics.optional_text(d.get("flip"), ".4f"),
         metrics.optional_text(d.get("flip_ratio"))]
        for v in s["methods"].values()
        if (d := v.get("denoised")) is not None
    ]  # fmt: skip
    if not rows:
        return ""
    header = ["method", "RMSE", "relMSE", "MSE ratio", "FLIP noisy", "FLIP denoised", "FLIP ratio"]
    return (
        "<h2>After denoising</h2><p>Every method's views denoised with Open Image Denoise"
        " (albedo and normal of the first hit); the reference is not denoised. FLIP: mean"
        " HDR-FLIP error, 0 = identical; ratio = path's over the method's.</p>"
        + _table(header, rows)
    )


def html(
    s: dict, images: dict, ref_images: dict, observers, out: Path, denoised: dict | None = None
) -> str:
    """The whole report as one HTML string (``denoised``: each method's denoised views)."""
    rows = [
        [v["label"], f"{v['seconds']:.2f}", f"{v['spp_mean']:.0f}", f"{v['rmse']:.4g}",
         f"{v['relmse']:.4g}", f"{v['mse_ratio']:.2f}", f"{v['speedup']:.2f}",
         f"{v['speedup_relmse']:.2f}", metrics.optional_text(v.get("speedup_block")),
         metrics.share_text(v.get("error_share"))]
        for v in s["methods"].values()
    ]  # fmt: skip
    overall = _table(
        [
            "method",
            "seconds",
            "spp/view",
            "RMSE",
            "relMSE",
            "MSE ratio",
            "speed-up (MSE)",
            "speed-up (relMSE)",
            "speed-up (8x8 block MSE)",
            "error share emit / edge / sharp / other",
        ],
        rows,
    )
    plots = "".join(f'<img src="{file_uri(out / p)}" alt="{p}"> ' for p in s.get("plots", []))
    ref = s["reference"]
    notes = "".join(f"<p><b>Note:</b> {escape(n)}</p>" for n in s["notes"])
    views = "".join(_view(s, o, images, ref_images[o.name], denoised) for o in observers)
    return f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>mvpt compare: {escape(s["scene"])}</title><style>{CSS}</style></head><body>
<h1>Does it help on my scene? {escape(s["scene"])}</h1>
<p>{len(s["observers"])} views, {s["time"]:g} s per method (equal wall time),
{escape(s["variant"])}.
Reference: {escape(ref["source"])}, {ref["spp"] or 0:.0f} spp. Mitsuba <code>path</code> sampler:
{escape(s["mitsuba_sampler"])}. Speed-up = time-to-equal-quality ratio over Mitsuba's path
((MSE x seconds) of path / of the method; the relMSE column uses relative MSE, which the
edges of directly seen lights do not dominate; the block column uses the MSE of 8 x 8 block
means, which shows low-frequency error). Error share: the part of a method's squared error (not
corrected for the reference's noise) in pixels that see a light, a geometric edge, a surface the
multi-view method does not share or a sharp gloss, or none of these (they overlap).</p>{notes}
<h2>Overall</h2>{overall}{_denoised_table(s)}<h2>Plots</h2>{plots}{_stats(s)}<h2>Views</h2>{views}
<script>{JS}</script></body></html>
"""
