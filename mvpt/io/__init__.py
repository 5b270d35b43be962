"""Output writers: linear EXR, sRGB PNG previews, contact sheets, stats.json, MP4,
adaptive sample maps, AOV channels and RGBA views, Looking Glass quilts; the output
folder checked before rendering (``prepare_out``); camera
files (NeRF transforms.json, COLMAP text models) read and written."""

from mvpt.io.aovs import exr_channels, rgba_image
from mvpt.io.cameras import read_cameras, write_colmap, write_nerf
from mvpt.io.contact import contact_sheet
from mvpt.io.exr import read_exr, read_exr_channels, write_exr
from mvpt.io.maps import write_adaptive_maps
from mvpt.io.outdir import prepare_out
from mvpt.io.png import to_srgb8, write_png
from mvpt.io.quilt import write_quilt
from mvpt.io.stats import read_stats, write_stats
from mvpt.io.video import write_mp4

__all__ = [
    "contact_sheet",
    "exr_channels",
    "read_cameras",
    "read_exr",
    "read_exr_channels",
    "prepare_out",
    "read_stats",
    "rgba_image",
    "to_srgb8",
    "write_adaptive_maps",
    "write_colmap",
    "write_exr",
    "write_mp4",
    "write_nerf",
    "write_png",
    "write_quilt",
    "write_stats",
]
