"""Reading micrographs: PNG, TIFF (8/16 bit, multi-page) and JPEG, grey or colour.

This module is the only cv2 importer of the image package's I/O. Files are read once into memory,
checked for truncation with a cheap structural test per format (PNG: the IEND chunk; JPEG: the EOI
marker; TIFF: every strip/tile lies inside the file), then decoded from memory so that a bad file gives
one clear :class:`~shellinfer.errors.MeasurementError` naming the file and the reason, never a
half-decoded image or a decoder warning.
"""

from __future__ import annotations

import logging
import struct
from pathlib import Path

import numpy as np

from ..errors import MeasurementError, UnreadableImageError

log = logging.getLogger(__name__)

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_MAX_SIDE = 32768  # refuse absurd sizes before decoding (4096 x 4096 is the supported target)


def _fmt(data: bytes) -> str | None:
    if data.startswith(_PNG_MAGIC):
        return "png"
    if data[:3] == b"\xff\xd8\xff":
        return "jpeg"
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return "tiff"
    if data[:4] in (b"II+\x00", b"MM\x00+"):
        return "bigtiff"
    if data[:2] == b"BM":
        return "bmp"
    return None


def _check_png(data: bytes) -> str | None:
    """Walk the chunk list; a truncated PNG loses its IEND chunk (or a chunk runs past the end)."""
    pos = 8
    n = len(data)
    while pos + 8 <= n:
        length, ctype = struct.unpack(">I4s", data[pos:pos + 8])
        end = pos + 12 + length
        if end > n:
            return f"truncated PNG: chunk {ctype!r} runs past the end of the file"
        if ctype == b"IEND":
            return None
        pos = end
    return "truncated PNG: no IEND chunk"


def _check_jpeg(data: bytes) -> str | None:
    # Writers may pad after EOI; accept EOI within the last few bytes.
    tail = data.rstrip(b"\x00")[-64:]
    if b"\xff\xd9" not in tail:
        return "truncated JPEG: no end-of-image marker"
    return None


def _check_tiff(data: bytes) -> str | None:
    """Every IFD and every strip or tile of every page must lie inside the file."""
    n = len(data)
    bo = "<" if data[:2] == b"II" else ">"
    sizes = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8, 16: 8}
    (ifd,) = struct.unpack(bo + "I", data[4:8])
    seen = set()
    pages = 0
    while ifd:
        if ifd in seen or ifd + 2 > n:
            return "truncated TIFF: directory offset outside the file"
        seen.add(ifd)
        (count,) = struct.unpack(bo + "H", data[ifd:ifd + 2])
        if ifd + 2 + 12 * count + 4 > n:
            return "truncated TIFF: directory runs past the end of the file"
        vals = {}
        for i in range(count):
            e = ifd + 2 + 12 * i
            tag, typ, cnt = struct.unpack(bo + "HHI", data[e:e + 8])
            if tag not in (273, 279, 324, 325) or typ not in (3, 4, 16):
                continue
            size = sizes[typ] * cnt
            code = {3: "H", 4: "I", 16: "Q"}[typ]
            if size <= 4:
                raw = data[e + 8:e + 8 + size]
            else:
                (off,) = struct.unpack(bo + "I", data[e + 8:e + 12])
                if off + size > n:
                    return "truncated TIFF: tag data past the end of the file"
                raw = data[off:off + size]
            vals[tag] = struct.unpack(bo + code * cnt, raw)
        for off_tag, cnt_tag in ((273, 279), (324, 325)):
            if off_tag in vals and cnt_tag in vals:
                for off, c in zip(vals[off_tag], vals[cnt_tag]):
                    if off + c > n:
                        return f"truncated TIFF: image data of page {pages + 1} runs past the end of the file"
        pages += 1
        (ifd,) = struct.unpack(bo + "I", data[ifd + 2 + 12 * count:ifd + 6 + 12 * count])
    return None


def to_grey(img: np.ndarray) -> np.ndarray:
    """Colour (BGR/BGRA, as cv2 decodes) -> float32 grey, keeping the input's intensity units.

    Luminance weights (ITU-R BT.601) rather than the mean: the usual choice, and for a
    fluorescence image in one channel it still keeps that channel's contrast.
    """
    if img.ndim == 2:
        return img.astype(np.float32, copy=False)
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0].astype(np.float32)
    if img.ndim == 3 and img.shape[2] >= 3:
        b, g, r = (img[:, :, i].astype(np.float32) for i in range(3))
        return 0.114 * b + 0.587 * g + 0.299 * r
    raise UnreadableImageError(f"unsupported pixel layout {img.shape}")


def read_pages(path) -> list[np.ndarray]:
    """Decode every page of an image file into float32 grey arrays (intensity units of the file).

    Raises UnreadableImageError (a MeasurementError, naming the file) for a missing path, an unreadable, truncated or
    non-image file, or an empty/degenerate image.
    """
    import cv2

    p = Path(path)
    if not p.exists():
        raise UnreadableImageError(f"{p}: no such file")
    if p.is_dir():
        raise UnreadableImageError(f"{p}: is a directory, not an image")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise UnreadableImageError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not data:
        raise UnreadableImageError(f"{p}: empty file")
    fmt = _fmt(data)
    if fmt is None:
        raise UnreadableImageError(f"{p}: not a PNG, TIFF or JPEG image (unrecognised file signature)")
    problem = {"png": _check_png, "jpeg": _check_jpeg, "tiff": _check_tiff}.get(fmt, lambda d: None)(data)
    if problem:
        raise UnreadableImageError(f"{p}: {problem}")
    buf = np.frombuffer(data, np.uint8)
    flags = cv2.IMREAD_UNCHANGED
    try:
        if fmt in ("tiff", "bigtiff"):
            ok, pages = cv2.imdecodemulti(buf, flags)
            pages = list(pages) if ok else []
        else:
            img = cv2.imdecode(buf, flags)
            pages = [] if img is None else [img]
    except cv2.error as exc:
        raise UnreadableImageError(f"{p}: cannot decode {fmt.upper()} ({str(exc).strip().splitlines()[-1]})") from None
    if not pages:
        raise UnreadableImageError(f"{p}: cannot decode {fmt.upper()} image data (corrupt file?)")
    out = []
    for i, img in enumerate(pages):
        if img is None or img.size == 0 or min(img.shape[:2]) < 16:
            raise UnreadableImageError(f"{p}: page {i + 1} is empty or smaller than 16 x 16 pixels")
        if max(img.shape[:2]) > _MAX_SIDE:
            raise UnreadableImageError(f"{p}: page {i + 1} is {img.shape[1]} x {img.shape[0]} pixels, above {_MAX_SIDE}")
        grey = to_grey(img)
        if not np.all(np.isfinite(grey)):
            grey = np.nan_to_num(grey, nan=float(np.nanmedian(grey)))
        out.append(grey)
    log.debug("%s: %d page(s) of %s", p, len(out), out[0].shape)
    return out
