"""The one way RoboGrasp decodes a JPEG it did not encode itself: header first, pixels after.

libjpeg allocates for the size a JPEG's frame header (SOF) states before it reads a pixel,
so a 200-byte file that claims 20000x20000 costs 1.2 GB and one that claims 40000x40000
makes OpenCV raise cv2.error. Episode files and bus peers are untrusted, so `decode_jpeg`
reads the size from the SOF marker itself (nothing is decoded), checks it against the size
the episode or the frame's envelope declares and against hard byte limits, and only then
calls cv2.imdecode. Only JPEG gets through: cv2.imdecode picks its decoder from the bytes,
so without the SOI check a "jpeg" frame could reach the PNG, TIFF or EXR decoders.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np

from robograsp.errors import FrameError

MAX_ENCODED_BYTES: Final = 16 * 2**20  # one encoded frame (the bus's MAX_FRAME_BYTES too)
# One decoded frame, H * W * 3 bytes: 4096x4096 fits. cv2's colour conversion copies it once,
# so a frame costs at most about twice this, well inside the ~256 MB a reader may add.
MAX_DECODED_BYTES: Final = 64 * 2**20

_SOI: Final = b"\xff\xd8"
# Frame headers libjpeg decodes to 8-bit images: baseline, extended, progressive Huffman.
_SOF_DECODED: Final = {0xC0: "baseline", 0xC1: "extended", 0xC2: "progressive"}
# Every other SOFn (lossless, hierarchical, arithmetic): a frame header we refuse.
_SOF_OTHER: Final = frozenset(range(0xC3, 0xD0)) - {0xC4, 0xC8, 0xCC}  # DHT, JPG, DAC
_STANDALONE: Final = frozenset({0x01, *range(0xD0, 0xD8)})  # TEM, RSTn: no length field
_NO_SOF: Final = frozenset({0xD8, 0xD9, 0xDA})  # SOI again, EOI, SOS before any SOF
# Bounds on the walk, so that a crafted 16 MiB frame of tiny segments or fill bytes cannot
# hold the caller (a zenoh callback) for seconds; encoders write a handful of segments
# (APP0/APP1, DQT, maybe a few ICC chunks) and no fill bytes before the frame header.
_MAX_SEGMENTS: Final = 256
_MAX_FILL: Final = 16


@dataclass(frozen=True)
class JpegHeader:
    """What a JPEG's frame header states: size [px], colour components, SOF marker."""

    width: int
    height: int
    components: int
    precision: int
    marker: int


def read_jpeg_header(data: bytes) -> JpegHeader:
    """The frame header of JPEG `data`, found by walking its marker segments.

    Nothing is decoded. Raises ValueError with the reason when `data` is not a JPEG or no
    well-formed SOF segment comes before the image data. Stricter than libjpeg (which skips
    stray bytes between segments), so whatever passes here, libjpeg reads the same header.
    """
    if not data.startswith(_SOI):
        raise ValueError("not a JPEG (no start-of-image marker)")
    i, n = 2, len(data)
    for _ in range(_MAX_SEGMENTS):
        if i >= n or data[i] != 0xFF:
            raise ValueError(f"malformed JPEG (no marker at byte {i})")
        start = i
        while i < n and data[i] == 0xFF and i - start <= _MAX_FILL:  # fill bytes, marker
            i += 1
        if i >= n:
            raise ValueError("malformed JPEG (ends inside a marker)")
        if data[i] == 0xFF:
            raise ValueError(f"malformed JPEG (over {_MAX_FILL} fill bytes at byte {start})")
        marker = data[i]
        i += 1
        if marker in _STANDALONE:
            continue
        if marker in _NO_SOF or marker == 0x00:
            raise ValueError("a JPEG without a frame header before its image data")
        if i + 2 > n or (length := int.from_bytes(data[i:i + 2], "big")) < 2 \
                or i + length > n:
            raise ValueError(f"malformed JPEG (segment 0x{marker:02X} at byte {i - 2} "
                             "runs past the end)")
        if marker in _SOF_DECODED or marker in _SOF_OTHER:
            if length < 8:
                raise ValueError("malformed JPEG (short frame header)")
            return JpegHeader(width=int.from_bytes(data[i + 5:i + 7], "big"),
                              height=int.from_bytes(data[i + 3:i + 5], "big"),
                              components=data[i + 7], precision=data[i + 2], marker=marker)
        i += length
    raise ValueError(f"malformed JPEG (no frame header in its first {_MAX_SEGMENTS} segments)")


def check_jpeg(data: bytes, width: int | None = None, height: int | None = None, *,
               where: str = "frame") -> JpegHeader:
    """Everything `decode_jpeg` checks before decoding; returns the header.

    width, height: the size [px] the episode or the envelope declares; None takes the
    header's (still under MAX_DECODED_BYTES). Raises FrameError naming `where`.
    """
    if not 0 < len(data) <= MAX_ENCODED_BYTES:
        raise FrameError(where, f"{len(data)} bytes; a frame must be 1.."
                                f"{MAX_ENCODED_BYTES} bytes")
    declared = width is not None or height is not None
    if declared and (width or 0) * (height or 0) * 3 > MAX_DECODED_BYTES:
        raise FrameError(where, f"declared size {width}x{height} would decode to "
                                f"{(width or 0) * (height or 0) * 3 / 2**20:.0f} MiB, over "
                                f"the {MAX_DECODED_BYTES // 2**20} MiB limit")
    try:
        header = read_jpeg_header(data)
    except ValueError as exc:
        raise FrameError(where, str(exc)) from None
    if header.marker not in _SOF_DECODED or header.precision != 8 \
            or header.components not in (1, 3):
        raise FrameError(where, f"unsupported JPEG (SOF 0x{header.marker:02X}, "
                                f"{header.precision}-bit, {header.components} components); "
                                "expected 8-bit baseline or progressive, grey or colour")
    if declared and (header.width, header.height) != (width, height):
        raise FrameError(where, f"JPEG header says {header.width}x"
                                f"{header.height}, but {width}x{height} is declared")
    if not 0 < header.width * header.height * 3 <= MAX_DECODED_BYTES:
        raise FrameError(where, f"JPEG header says {header.width}x"
                                f"{header.height}; a frame must decode to 1.."
                                f"{MAX_DECODED_BYTES // 2**20} MiB")
    return header


def decode_jpeg(data: bytes | np.ndarray, width: int | None = None,
                height: int | None = None, *, where: str = "frame") -> np.ndarray:
    """JPEG bytes -> (H, W, 3) uint8 RGB, after `check_jpeg`; FrameError otherwise."""
    raw = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    header = check_jpeg(raw, width, height, where=where)
    try:
        bgr = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error as exc:
        raise FrameError(where, f"not decodable: {str(exc).strip()}") from None
    want = (header.height, header.width, 3)
    if bgr is None:
        raise FrameError(where, "not a decodable JPEG")
    if bgr.shape != want:
        raise FrameError(where, f"decodes to {bgr.shape}, expected {want}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
