"""Pictures of views behind one interface: rendered (generated worlds), a directory, or none.

An `ImageSource` answers ``view_image(scan, viewpoint, view)`` (one of the 36 views) and
``panorama(scan, viewpoint)`` (a 360° strip of the horizon views), either as a PIL image or None
when it has no picture. Real R2R data ships without images: users with Matterport skybox crops
plug them in as a directory ``{root}/{scan}/{viewpoint}_{view}.{jpg,jpeg,png,webp,tif,tiff}`` (the suffix in
any case: ``.JPG`` and ``.Jpg`` are found too). Torch-free; Pillow is imported here, numpy only
for a float or 32-bit picture, the renderer only when a generated world asks for it.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path
from typing import Protocol

from PIL import Image, ImageOps, UnidentifiedImageError

from core.errors import DataError, UnknownIdError
from core.world.views import HEADING_BINS, VIEWS_PER_VIEWPOINT

IMAGE_SUFFIXES = (".jpg", ".png", ".jpeg", ".webp", ".tif", ".tiff")  # looked for in this order, in any case (see _LOOKED_FOR)
PANORAMA_ROW = 1  # the horizon row


class ImageSource(Protocol):
    """Anything that can show a view (and a viewpoint's panorama) as a picture."""

    def view_image(self, scan: str, viewpoint: str, view: int) -> Image.Image | None: ...

    def panorama(self, scan: str, viewpoint: str) -> Image.Image | None: ...


def check_view(view: int) -> int:
    """A view index, validated to 0..35."""
    if not isinstance(view, int) or isinstance(view, bool) or not 0 <= view < VIEWS_PER_VIEWPOINT:
        raise UnknownIdError(f"view {view!r} is out of range 0..35")
    return view


class NoImages:
    """The source of a dataset without pictures: always None."""

    def view_image(self, scan: str, viewpoint: str, view: int) -> Image.Image | None:
        check_view(view)
        return None

    def panorama(self, scan: str, viewpoint: str) -> Image.Image | None:
        return None


class DirectoryImages:
    """Per-view image files ``{root}/{scan}/{viewpoint}_{view}{suffix}``, one of `IMAGE_SUFFIXES`
    in any case (``.jpg``, ``.JPG``, ``.Jpg``); a missing file → None. Of files that differ only in
    the suffix, the first of `_LOOKED_FOR` is shown: every lower-case suffix (in `IMAGE_SUFFIXES`
    order) before any upper-case one, and those before any mixed-case one (``v_0.png`` over
    ``v_0.JPG``, ``v_0.JPG`` over ``v_0.JPg`` over ``v_0.Jpg``).

    The panorama joins the 12 horizon views side by side (heading order, left to right) when all
    of them exist, each scaled to the height of the first.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise DataError(self.root, f"image directory not found (expected {{root}}/{{scan}}/{{viewpoint}}_{{view}}{SUFFIXES_SHOWN})")

    def __repr__(self) -> str:
        return f"DirectoryImages({str(self.root)!r})"

    def path(self, scan: str, viewpoint: str, view: int) -> Path | None:
        """The file of a view, the first spelling of `_LOOKED_FOR` that is a file, or None when there
        is none. No directory listing: one ``stat`` a spelling tried; a miss tries all 72 when the
        scan's folder exists, the 12 lower- and upper-case ones (and the folder) when it does not."""
        check_view(view)
        if any(sep in part for part in (scan, viewpoint) for sep in ("/", "\\", "..")):
            raise UnknownIdError(f"invalid scan or viewpoint id {scan!r}/{viewpoint!r}")
        stem = os.path.join(self.root, scan, f"{viewpoint}_{view}")
        found = _first_file(stem, _ONE_CASE)
        if found is None and os.path.isdir(os.path.dirname(stem)):
            found = _first_file(stem, _MIXED_CASE)
        return None if found is None else Path(found)

    def holds_scan(self, scan: str) -> bool:
        """Whether ``{root}/{scan}/`` holds at least one file `path` would find (any viewpoint):
        False for a folder of another layout or naming (e.g. Matterport's skybox files)."""
        folder = self.root / scan
        return folder.is_dir() and any(_is_view_file(entry.name) for entry in folder.iterdir())

    def view_image(self, scan: str, viewpoint: str, view: int) -> Image.Image | None:
        """The view's picture in RGB, None without a file; a file Pillow cannot read (damaged, not an
        image, over Pillow's decompression-bomb limit) is a `DataError` naming it."""
        path = self.path(scan, viewpoint, view)
        return None if path is None else _read(path)

    def view_thumbnail(self, scan: str, viewpoint: str, view: int, size: tuple[int, int]) -> Image.Image | None:
        """`view_image` reduced to fit ``size`` (aspect kept), for a card: a JPEG is decoded at the
        smallest of its 1/2, 1/4, 1/8 scales that still covers ``size`` (``Image.draft``), about ten
        times faster than decoding a 1280x1024 picture whole. None and errors as `view_image`."""
        path = self.path(scan, viewpoint, view)
        return None if path is None else _read(path, size)

    def panorama(self, scan: str, viewpoint: str) -> Image.Image | None:
        views = [self.view_image(scan, viewpoint, h + HEADING_BINS * PANORAMA_ROW) for h in range(HEADING_BINS)]
        if any(v is None for v in views):
            return None
        return join_strip(views)  # type: ignore[arg-type]


def _mixed_cases(suffix: str) -> list[str]:
    """Every spelling of ``suffix`` in neither all lower nor all upper case, in code-point order
    (``.JPg`` before ``.Jpg``): 6 for ``.jpg``, 14 for ``.jpeg``."""
    spellings = {"".join(letters) for letters in itertools.product(*((c.lower(), c.upper()) for c in suffix))}
    return sorted(spellings - {suffix.lower(), suffix.upper()})


def _first_file(stem: str, suffixes: tuple[str, ...]) -> str | None:
    """``stem + suffix`` for the first of ``suffixes`` that names a file, else None."""
    return next((stem + suffix for suffix in suffixes if os.path.isfile(stem + suffix)), None)


_ONE_CASE = IMAGE_SUFFIXES + tuple(suffix.upper() for suffix in IMAGE_SUFFIXES)
_MIXED_CASE = tuple(itertools.chain.from_iterable(_mixed_cases(suffix) for suffix in IMAGE_SUFFIXES))
#: the suffixes `DirectoryImages.path` tries, in order (the first that exists is shown): each of
#: `IMAGE_SUFFIXES`, then each in upper case, then each one's mixed-case spellings (`_mixed_cases`)
_LOOKED_FOR = _ONE_CASE + _MIXED_CASE
#: the suffixes as messages name them
SUFFIXES_SHOWN = ".jpg, .jpeg, .png, .webp, .tif or .tiff (in any case)"

#: the ``{view}`` parts of the file names `DirectoryImages.path` builds: "0" to "35", unpadded
_VIEW_NAMES = frozenset(str(view) for view in range(VIEWS_PER_VIEWPOINT))


def _is_view_file(name: str) -> bool:
    """Whether a file name is ``{viewpoint}_{view}{suffix}`` as `DirectoryImages.path` builds it."""
    path = Path(name)
    viewpoint, _, view = path.stem.rpartition("_")
    return path.suffix.lower() in IMAGE_SUFFIXES and bool(viewpoint) and view in _VIEW_NAMES


def _read(path: Path, fit: tuple[int, int] | None = None) -> Image.Image:
    """The picture of ``path`` as `as_rgb` makes it, reduced to fit ``fit`` when given (a JPEG
    decoded at a reduced scale); `DataError` naming the file when Pillow cannot read it. The file
    is opened here, not by Pillow: Pillow memory-maps an uncompressed grey TIFF it opens by path
    and then drops its orientation tag without turning the picture (Pillow 13)."""
    try:
        with open(path, "rb") as file, Image.open(file) as image:
            if fit is None:
                return as_rgb(image)
            image.draft(None, fit)  # JPEG only: decode at 1/2, 1/4 or 1/8 scale, still covering fit
            picture = as_rgb(image)
            picture.thumbnail(fit)
            return picture
    except Image.DecompressionBombError as exc:  # not an OSError: it failed the whole step
        raise DataError(path, f"too large to read ({exc})") from None
    except OSError as exc:
        raise DataError(path, f"not a readable image ({_why_unreadable(path, exc)})") from None


def _why_unreadable(path: Path, exc: OSError) -> str:
    """Pillow's reason, or "an empty file" for a file of 0 bytes (Pillow: "cannot identify");
    "cannot identify image file" without Pillow's repr of the open file (the error names the path)."""
    try:
        empty = path.stat().st_size == 0
    except OSError:
        empty = False
    if empty:
        return "an empty file: 0 bytes"
    return "cannot identify image file" if isinstance(exc, UnidentifiedImageError) else str(exc)


#: modes of more than 8 bits a channel that ``convert("RGB")`` clips (a 16-bit grey 1000 of 65535 → white)
_WIDE_GREY = frozenset({"I", "I;16", "I;16L", "I;16B", "I;16N"})
#: the grey `_stretched` shows a picture of one finite value in (no contrast to show: mid-grey, not "all dark")
CONSTANT_GREY = 128


def as_rgb(image: Image.Image) -> Image.Image:
    """A picture as RGB, upright: turned as its EXIF orientation says (phone photos are stored
    sideways with a tag), and grey of more than 8 bits scaled to 8 rather than clipped: 16-bit
    grey (``I;16``, and ``I`` within 0..65535, which Pillow reads some 16-bit files as) by
    ``v / 256``; float (``F``: a depth map, an HDR render) and ``I`` beyond 0..65535, which have no
    full scale, to their own range (`_stretched`)."""
    image = ImageOps.exif_transpose(image)
    if image.mode == "F" or (image.mode == "I" and not _within_16_bits(image)):
        image = _stretched(image)
    elif image.mode in _WIDE_GREY:
        image = image.convert("I").point(lambda v: v * (1 / 256)).convert("L")
    return image.convert("RGB")


def _within_16_bits(image: Image.Image) -> bool:
    """Whether an ``I`` picture's values all lie in 0..65535."""
    low, high = image.getextrema()
    return 0 <= low and high <= 65535


def _stretched(image: Image.Image) -> Image.Image:
    """An ``F`` or ``I`` picture as 8-bit grey (``L``) scaled to its finite min..max: min black, max
    white; NaN and -inf black, +inf white; a picture of one finite value `CONSTANT_GREY`, one of
    none black (and white at +inf). Scaled in float64: max - min of float32 can overflow it, and
    float32 would blur a small range far from 0."""
    import numpy as np  # only for such pictures: the studio and the CLI start without numpy

    values = np.asarray(image)  # float32 (F) or int32 (I)
    finite = np.isfinite(values)
    grey = np.zeros(values.shape)
    if finite.any():
        counted = values if finite.all() else values[finite]  # a copy only of a picture with NaN or inf
        low, high = float(counted.min()), float(counted.max())
        if high > low:
            grey = (values - np.float64(low)) * (255 / (high - low))  # float64, not float32 (NEP 50)
        else:
            grey.fill(CONSTANT_GREY)
    if not finite.all():
        grey[~finite] = np.where(values[~finite] == np.inf, 255.0, 0.0)
    return Image.fromarray(np.floor(grey + 0.5).astype(np.uint8))  # 2-D uint8: mode L


def join_strip(images: list[Image.Image]) -> Image.Image:
    """Images side by side, each scaled to the first one's height."""
    height = images[0].height
    scaled = [im if im.height == height else im.resize((max(1, round(im.width * height / im.height)), height)) for im in images]
    strip = Image.new("RGB", (sum(im.width for im in scaled), height))
    x = 0
    for im in scaled:
        strip.paste(im, (x, 0))
        x += im.width
    return strip


def open_image_source(dataset_root: str | Path, cache_dir: str | Path | None = None,
                      images_dir: str | Path | None = None) -> ImageSource:
    """The source for a dataset: a directory of images when ``images_dir`` is given, the renderer
    when the dataset is a generated world (it has ``ledger/``), else `NoImages`."""
    if images_dir is not None:
        return DirectoryImages(images_dir)
    root = Path(dataset_root).expanduser()
    if (root / "ledger").is_dir():
        from core.procgen.render import RenderedImages

        return RenderedImages(root, cache_dir)
    return NoImages()
