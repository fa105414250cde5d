"""Reading a user's image file, checked: one reader for the entry points that take images from a
user (`refine`, `bench refine3d`, `viz`), so that every one of them refuses the same bad files
with the same message naming the file and its dataset record (docs/bad_input.md).

    rgb = read_rgb(path)                                   # (H, W, 3) uint8 RGB
    rgb = read_rgb(path, record=image, dataset="ds.json")  # and the file must be record's W x H

Refused (DataError): a missing file, a file that is not a decodable image, a JPEG without its
end-of-image marker or a PNG without its IEND chunk (a truncated download or copy: OpenCV would
decode it with a grey or black lower part and only a warning), and a file whose size differs
from the dataset record's width x height (K and every 2D box are in those pixels).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .errors import DataError

JPEG_SOI, JPEG_EOI = b"\xff\xd8", b"\xff\xd9"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def truncation(data: bytes) -> str | None:
    """Why the bytes are a cut-off JPEG or PNG, or None (other formats are left to the decoder)."""
    if data.startswith(JPEG_SOI) and not data.rstrip(b"\x00\r\n ").endswith(JPEG_EOI):
        return "truncated JPEG (no end-of-image marker): the file was cut off"
    if data.startswith(PNG_MAGIC) and b"IEND" not in data[-16:]:
        return "truncated PNG (no IEND chunk): the file was cut off"
    return None


def record_name(record: dict) -> str:
    return f"image id {record.get('id')} ({record.get('file_path')})"


def read_rgb(path: str | Path, record: dict | None = None, dataset: str | Path | None = None) -> np.ndarray:
    """The image as RGB uint8 (H, W, 3); with its dataset record, its size must be the record's."""
    path = Path(path)

    def refuse(why: str) -> DataError:  # named by the dataset record when there is one, else by the file
        if record is None:
            return DataError(path, None, why)
        return DataError(dataset or path, record_name(record), f"{why}: {path}")

    if not path.is_file():
        raise refuse("image file not found")
    data = path.read_bytes()
    why = truncation(data)
    if why:
        raise refuse(why)
    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise refuse("cannot read image (not an image file, or corrupt)")
    if record is not None and (bgr.shape[1], bgr.shape[0]) != (int(record["width"]), int(record["height"])):
        raise refuse(
            f"the file is {bgr.shape[1]}x{bgr.shape[0]} but the dataset says "
            f"{record['width']}x{record['height']} (width x height)"
        )
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


__all__ = ["read_rgb", "truncation"]
