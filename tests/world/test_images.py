"""Image sources: none, a directory of per-view files, and the choice between them and the
renderer (`open_image_source`)."""

from __future__ import annotations

import pytest
from PIL import Image

from core.errors import DataError, UnknownIdError
from core.world.images import DirectoryImages, NoImages, join_strip, open_image_source


def _write(root, scan, vp, view, colour, suffix="png", size=(64, 48)):
    folder = root / scan
    folder.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", size, colour).save(folder / f"{vp}_{view}.{suffix}")


def test_no_images_answers_none_but_checks_the_view():
    source = NoImages()
    assert source.view_image("s", "v", 0) is None and source.panorama("s", "v") is None
    with pytest.raises(UnknownIdError, match="out of range"):
        source.view_image("s", "v", 36)


def test_directory_images_reads_png_and_jpg_and_misses_are_none(tmp_path):
    _write(tmp_path, "scanA", "vp1", 3, (200, 10, 10))
    _write(tmp_path, "scanA", "vp1", 4, (10, 200, 10), suffix="jpg")
    source = DirectoryImages(tmp_path)
    red = source.view_image("scanA", "vp1", 3)
    assert red.mode == "RGB" and red.getpixel((5, 5)) == (200, 10, 10)
    green = source.view_image("scanA", "vp1", 4)
    assert abs(green.getpixel((5, 5))[1] - 200) < 8
    assert source.view_image("scanA", "vp1", 5) is None and source.view_image("other", "vp1", 3) is None
    assert source.panorama("scanA", "vp1") is None  # not all 12 horizon views exist
    with pytest.raises(UnknownIdError):
        source.view_image("../etc", "vp1", 3)


def test_directory_panorama_joins_the_horizon_views_in_heading_order(tmp_path):
    for h in range(12):
        _write(tmp_path, "s", "v", 12 + h, (h * 20, 0, 0), size=(40 if h else 80, 30 if h else 60))
    strip = DirectoryImages(tmp_path).panorama("s", "v")
    assert strip.size == (80 * 12, 60)  # every view scaled to the first one's height
    assert [strip.getpixel((80 * h + 5, 5))[0] for h in range(12)] == [h * 20 for h in range(12)]


def test_directory_errors_name_the_path(tmp_path):
    with pytest.raises(DataError, match="image directory not found"):
        DirectoryImages(tmp_path / "missing")
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "v_0.png").write_bytes(b"not a png")
    with pytest.raises(DataError, match=r"v_0\.png: not a readable image"):
        DirectoryImages(tmp_path).view_image("s", "v", 0)
    (tmp_path / "s" / "v_1.jpg").write_bytes(b"")  # an interrupted copy: Pillow says only "cannot identify image file"
    with pytest.raises(DataError, match=r"v_1\.jpg: not a readable image \(an empty file: 0 bytes\)"):
        DirectoryImages(tmp_path).view_thumbnail("s", "v", 1, (240, 180))


def test_open_image_source_picks_directory_renderer_or_none(tmp_path):
    plain = tmp_path / "r2r"
    plain.mkdir()
    assert isinstance(open_image_source(plain), NoImages)
    images = tmp_path / "images"
    images.mkdir()
    assert isinstance(open_image_source(plain, images_dir=images), DirectoryImages)
    generated = tmp_path / "world"
    (generated / "ledger").mkdir(parents=True)
    source = open_image_source(generated, tmp_path / "cache")
    assert type(source).__name__ == "RenderedImages" and source.root == generated
    assert isinstance(open_image_source(generated, images_dir=images), DirectoryImages)


def test_join_strip_scales_to_the_first_height():
    strip = join_strip([Image.new("RGB", (10, 20)), Image.new("RGB", (20, 40))])
    assert strip.size == (20, 20)


def test_directory_images_find_upper_case_and_webp_suffixes(tmp_path):
    """Cameras and Windows tools write ``.JPG``; ``.JPG``, ``.PNG``, ``.JPEG`` and ``.webp`` files
    were silently no picture (every card a caption card), and a folder of them held no view
    (`holds_scan` False); each is found now, the lower-case name first when both exist."""
    for view, suffix in enumerate(("JPG", "PNG", "JPEG", "webp", "WEBP")):
        _write(tmp_path, "upper", "vp", view, (200, 10, 10), suffix=suffix)
    source = DirectoryImages(tmp_path)
    assert [source.path("upper", "vp", view).name for view in range(5)] == ["vp_0.JPG", "vp_1.PNG", "vp_2.JPEG", "vp_3.webp",
                                                                          "vp_4.WEBP"]
    assert all(abs(source.view_image("upper", "vp", view).getpixel((5, 5))[0] - 200) < 8 for view in range(5))
    assert source.holds_scan("upper")
    _write(tmp_path, "upper", "vp", 0, (10, 10, 200), suffix="jpg")
    assert source.path("upper", "vp", 0).name == "vp_0.jpg"
    _write(tmp_path, "other", "vp", 0, (0, 0, 0), suffix="bmp")  # not a suffix looked for
    assert source.view_image("other", "vp", 0) is None and not source.holds_scan("other")


def test_a_picture_over_pillows_size_limit_is_a_data_error_naming_it(tmp_path, monkeypatch):
    """Pillow refuses an image of more than twice ``MAX_IMAGE_PIXELS`` with DecompressionBombError,
    which is not an OSError: it escaped `view_image` and failed the studio's whole step; now it
    is a `DataError` naming the file, which the step shows as that card's reason."""
    from app.studio.episode import _picture

    _write(tmp_path, "s", "v", 0, (200, 10, 10), size=(64, 48))
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)  # 3072 pixels > 2 x 1000: a real file over the limit
    source = DirectoryImages(tmp_path)
    with pytest.raises(DataError, match=r"v_0\.png: too large to read \(Image size \(3072 pixels\) exceeds limit"):
        source.view_image("s", "v", 0)
    picture, why = _picture(source, "s", "v", 0)
    assert picture is None and "too large to read" in why


def test_sixteen_bit_grey_and_exif_rotated_pictures_are_shown_as_they_look(tmp_path):
    """A 16-bit grey PNG (mode I;16) came out white (``convert("RGB")`` clips 1000 of 65535 to
    255) and a phone photo stored sideways with an EXIF orientation tag came out sideways; now
    the grey is scaled to 8 bits and the photo turned upright. Palette, CMYK and grey pictures
    were right and stay so."""
    folder = tmp_path / "s"
    folder.mkdir()
    Image.new("I;16", (64, 48), 64000).save(folder / "v_0.png")  # 64000 of 65535: light grey
    Image.new("I;16", (64, 48), 1000).save(folder / "v_1.png")  # nearly black
    sideways = Image.new("RGB", (64, 32), (200, 10, 10))
    sideways.paste((10, 10, 200), (0, 0, 32, 32))  # blue left half as stored
    exif = Image.Exif()
    exif[0x0112] = 6  # "rotate 90° clockwise to view"
    sideways.save(folder / "v_2.jpg", exif=exif)
    Image.new("CMYK", (64, 48), (0, 255, 255, 0)).save(folder / "v_3.jpg")
    source = DirectoryImages(tmp_path)
    assert Image.open(folder / "v_0.png").mode.startswith("I")
    assert source.view_image("s", "v", 0).getpixel((5, 5)) == (250, 250, 250)
    assert source.view_image("s", "v", 1).getpixel((5, 5)) == (3, 3, 3)
    upright = source.view_image("s", "v", 2)
    assert upright.size == (32, 64)  # turned: blue on top
    assert upright.getpixel((16, 5))[2] > 150 and upright.getpixel((16, 58))[0] > 150
    assert source.view_image("s", "v", 3).getpixel((5, 5))[0] > 200


def test_the_studio_reads_a_cards_picture_reduced_not_whole(tmp_path):
    """Opening a step decoded each candidate's file whole (a 1280x1024 JPEG: ~35 ms, ~10x a
    reduced decode) only to shrink it to 240x180; `_picture` now asks `view_thumbnail`, which
    decodes a JPEG at a reduced scale (Image.draft) and returns the card-sized picture, upright."""
    from app.studio.episode import _picture

    _write(tmp_path, "s", "v", 0, (200, 10, 10), suffix="jpg", size=(1280, 1024))
    _write(tmp_path, "s", "v", 1, (10, 200, 10), suffix="png", size=(1280, 1024))
    sideways = Image.new("RGB", (1280, 640), (200, 10, 10))
    sideways.paste((10, 10, 200), (0, 0, 640, 640))
    exif = Image.Exif()
    exif[0x0112] = 6
    sideways.save(tmp_path / "s" / "v_2.jpg", exif=exif)
    source = DirectoryImages(tmp_path)
    red, _ = _picture(source, "s", "v", 0)
    assert red.size == (225, 180) and abs(red.getpixel((5, 5))[0] - 200) < 8
    green, _ = _picture(source, "s", "v", 1)
    assert green.size == (225, 180) and green.getpixel((5, 5)) == (10, 200, 10)
    upright, _ = _picture(source, "s", "v", 2)
    assert upright.size == (90, 180) and upright.getpixel((45, 10))[2] > 150 and upright.getpixel((45, 170))[0] > 150
    assert source.view_thumbnail("s", "v", 3, (240, 180)) is None
    assert source.view_image("s", "v", 0).size == (1280, 1024)  # the whole picture for export --captioner


def test_mixed_case_suffixes_are_found(tmp_path):
    """A camera export named ``.Jpg``, ``.jPeG``, ``.Png`` or ``.WebP`` was no picture (only the
    all-lower and all-upper spellings were tried, and `holds_scan` matched only those); every
    spelling is found now."""
    for view, suffix in enumerate(("Jpg", "jPeG", "Png", "WebP")):
        _write(tmp_path, "mixed", "vp", view, (200, 10, 10), suffix=suffix)
    source = DirectoryImages(tmp_path)
    assert [source.path("mixed", "vp", view).name for view in range(4)] == ["vp_0.Jpg", "vp_1.jPeG", "vp_2.Png",
                                                                          "vp_3.WebP"]
    assert all(abs(source.view_thumbnail("mixed", "vp", view, (32, 24)).getpixel((5, 5))[0] - 200) < 8
               for view in range(4))
    (tmp_path / "only").mkdir()
    Image.new("RGB", (8, 8)).save(tmp_path / "only" / "vp_7.pNG")
    assert source.holds_scan("only") and source.path("only", "vp", 6) is None


def test_of_files_differing_only_in_the_suffixes_case_the_documented_one_wins(tmp_path):
    """``vp_0.jpg`` beside ``vp_0.JPG`` (and mixed spellings): all lower case wins, then all upper,
    then the mixed spellings in code-point order (``.JPg`` before ``.Jpg``), whatever order the
    files were made in."""
    folder = tmp_path / "both"
    folder.mkdir()
    (folder / "probe.jpg").write_bytes(b"")
    if (folder / "probe.JPG").exists():
        pytest.skip("a case-insensitive file system holds one file of each name")
    for suffix in ("Jpg", "JPg", "JPG", "jpg", "png"):  # made last to first: the order of making does not decide
        _write(tmp_path, "both", "vp", 0, (0, 0, 0), suffix=suffix)
        if suffix not in ("jpg", "png"):
            _write(tmp_path, "both", "vp", 1, (0, 0, 0), suffix=suffix)
    source = DirectoryImages(tmp_path)
    assert source.path("both", "vp", 0).name == "vp_0.jpg"
    assert source.path("both", "vp", 1).name == "vp_1.JPG"
    (folder / "vp_1.JPG").unlink()
    assert source.path("both", "vp", 1).name == "vp_1.JPg"


def test_tiff_pictures_are_found(tmp_path):
    """A depth map or an HDR render is saved as TIFF (PNG, JPEG and WebP hold no 32-bit grey):
    ``.tif`` and ``.tiff`` files, in any case, were no picture; they are found and shown now."""
    for view, suffix in enumerate(("tif", "tiff", "TIF", "Tiff")):
        _write(tmp_path, "s", "vp", view, (200, 10, 10), suffix=suffix)
    source = DirectoryImages(tmp_path)
    assert [source.path("s", "vp", view).name for view in range(4)] == ["vp_0.tif", "vp_1.tiff", "vp_2.TIF", "vp_3.Tiff"]
    assert source.view_image("s", "vp", 3).getpixel((5, 5)) == (200, 10, 10)


def _grey_tiff(path, mode, rows):
    """A TIFF of ``mode`` ("F" or "I") whose pixel (x, y) is ``rows[y][x]``, written by Pillow."""
    image = Image.new(mode, (len(rows[0]), len(rows)))
    for y, row in enumerate(rows):
        for x, value in enumerate(row):
            image.putpixel((x, y), value)
    image.save(path)
    with Image.open(path) as written:
        assert written.mode == mode


def _greys(picture):
    """The red channel of each pixel of a grey RGB picture, row by row (and that it is grey)."""
    rows = [[picture.getpixel((x, y)) for x in range(picture.width)] for y in range(picture.height)]
    assert all(r == g == b for row in rows for r, g, b in row)
    return [[r for r, _, _ in row] for row in rows]


def test_float_and_32_bit_pictures_are_scaled_to_their_own_range_not_clipped(tmp_path):
    """A float ("F") picture, a depth map in metres or an HDR render, was cast to 8 bits: -2.0 → 0,
    6.0 → 6, 300.0 → 255, nearly all black. It is shown scaled to its own finite min..max as
    grey: min black, max white; NaN black, +inf white, -inf black; a constant picture mid-grey
    (128), one of no finite value black. A 32-bit integer ("I") picture beyond 0..65535 was
    clipped the same way and is scaled so too; one within 0..65535 is 16-bit grey, ``v / 256``,
    as an "I;16" picture is (Pillow reads some 16-bit files as "I")."""
    folder = tmp_path / "s"
    folder.mkdir()
    nan, inf = float("nan"), float("inf")
    _grey_tiff(folder / "v_0.tif", "F", [[-2.0, 2.0, 6.0], [nan, inf, -inf]])
    _grey_tiff(folder / "v_1.tif", "F", [[3.5, 3.5], [3.5, nan]])
    _grey_tiff(folder / "v_2.tif", "F", [[nan, nan], [nan, -inf]])
    _grey_tiff(folder / "v_3.tif", "F", [[-3e38, 3e38]])  # max - min overflows float32
    _grey_tiff(folder / "v_4.tif", "I", [[-1000, 499_500], [1_000_000, 1_000_000]])
    _grey_tiff(folder / "v_5.tif", "I", [[64000, 1000]])
    Image.new("I;16", (2, 1), 64000).save(folder / "v_6.tif")
    source = DirectoryImages(tmp_path)
    assert _greys(source.view_image("s", "v", 0)) == [[0, 128, 255], [0, 255, 0]]
    assert _greys(source.view_image("s", "v", 1)) == [[128, 128], [128, 0]]
    assert _greys(source.view_image("s", "v", 2)) == [[0, 0], [0, 0]]
    assert _greys(source.view_image("s", "v", 3)) == [[0, 255]]
    assert _greys(source.view_image("s", "v", 4)) == [[0, 128], [255, 255]]
    assert _greys(source.view_image("s", "v", 5)) == [[250, 3]]
    assert _greys(source.view_image("s", "v", 6)) == [[250, 250]]
    assert _greys(source.view_thumbnail("s", "v", 0, (240, 180))) == [[0, 128, 255], [0, 255, 0]]


def test_an_uncompressed_grey_tiff_is_turned_as_its_orientation_tag_says(tmp_path):
    """Pillow reads an uncompressed 8- or 16-bit grey TIFF opened by path through a memory map,
    and on that path drops its orientation tag without turning the picture: a grey scan stored
    sideways came out sideways (an RGB or a compressed TIFF was turned). `DirectoryImages` opens
    the file itself, so every TIFF is turned alike; an unreadable file still names the problem."""
    folder = tmp_path / "s"
    folder.mkdir()
    exif = Image.Exif()
    exif[0x0112] = 6  # "rotate 90° clockwise to view"
    for view, mode in enumerate(("L", "I;16", "RGB", "F")):
        Image.new(mode, (64, 32)).save(folder / f"v_{view}.tif", exif=exif)
    Image.new("L", (64, 32)).save(folder / "v_4.tif", exif=exif, compression="tiff_deflate")
    source = DirectoryImages(tmp_path)
    assert [source.view_image("s", "v", view).size for view in range(5)] == [(32, 64)] * 5
    assert source.view_thumbnail("s", "v", 1, (240, 180)).size == (32, 64)  # the card's path too
    (folder / "v_5.tif").write_bytes(b"not a tiff")
    with pytest.raises(DataError, match=r"v_5\.tif: not a readable image \(cannot identify image file\)$"):
        source.view_image("s", "v", 5)
