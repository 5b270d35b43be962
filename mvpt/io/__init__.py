"""Output writers: linear EXR, sRGB PNG previews, contact sheets, stats.json, MP4,
adaptive sample maps, AOV channels and RGBA views."""

from mvpt.io.aovs import exr_channels, rgba_image
from mvpt.io.contact import contact_sheet
from mvpt.io.exr import read_exr, read_exr_channels, write_exr
from mvpt.io.maps import write_adaptive_maps
from mvpt.io.png import to_srgb8, write_png
from mvpt.io.stats import read_stats, write_stats
from mvpt.io.video import write_mp4

__all__ = [
    "contact_sheet",
    "exr_channels",
    "read_exr",
    "read_exr_channels",
    "read_stats",
    "rgba_image",
    "to_srgb8",
    "write_adaptive_maps",
    "write_exr",
    "write_mp4",
    "write_png",
    "write_stats",
]
