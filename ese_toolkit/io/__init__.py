"""Reading and writing images, finding renders, and their per-render metadata.

EXR goes through OpenEXR 3.x (:mod:`.exr`); PFM, HDR, TIFF and the rest through
OpenImageIO (:mod:`.oiio`). :data:`READ_IMAGE_METHODS` maps a reader's name to
its function; :func:`read_image` picks one by file extension.
"""

from __future__ import annotations

from .discovery import IMAGE_EXTENSIONS, RenderSet, discover_renders
from .image import Image
from .metadata import METADATA_CONVENTIONS, MetadataConvention, RenderMeta, render_metadata, write_sidecar
from .readers import READ_IMAGE_METHODS, read_header, read_image, read_layers
from .exr import write_exr

__all__ = [
    "IMAGE_EXTENSIONS",
    "METADATA_CONVENTIONS",
    "READ_IMAGE_METHODS",
    "Image",
    "MetadataConvention",
    "RenderMeta",
    "RenderSet",
    "discover_renders",
    "read_header",
    "read_image",
    "read_layers",
    "render_metadata",
    "write_exr",
    "write_sidecar",
]
