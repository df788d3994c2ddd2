"""Byte encoders and decoders of the shard fields. Nothing here pickles or unpickles.

Every decoder checks what it got (dtype, channels) and raises :class:`DecodeError` naming the field, so
a corrupt member never turns into a silently wrong array.
"""

from __future__ import annotations

import io
import json

import cv2
import numpy as np
import OpenEXR

JPEG_QUALITY = 95


class DecodeError(ValueError):
    """A field's bytes could not be decoded into what the format promises."""


def encode_jpg(rgb: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """(H, W, 3) uint8 RGB -> baseline JPEG bytes, deterministic.

    Chroma is NOT subsampled (4:4:4): on textured content 4:2:0 costs about 5 dB of PSNR (measured on the
    synthetic scenes at 518x392: 36.4 dB at 4:2:0 vs 41.3 dB at 4:4:4, quality 95) for about 25% fewer
    bytes, and colour edges matter to a dense geometry model."""
    params = [cv2.IMWRITE_JPEG_QUALITY, quality, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def encode_png(img: np.ndarray) -> bytes:
    """(H, W) uint8/uint16 or (H, W, 3) uint8 RGB -> PNG bytes (lossless)."""
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def decode_image(data: bytes, name: str, channels: int, dtype=np.uint8) -> np.ndarray:
    """JPEG/PNG bytes -> (H, W) or (H, W, 3) RGB array of ``dtype``; raises DecodeError on mismatch."""
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise DecodeError(f"{name}: not a decodable image ({len(data)} bytes)")
    if arr.dtype != dtype:
        raise DecodeError(f"{name}: decoded dtype {arr.dtype}, expected {np.dtype(dtype)}")
    got = 1 if arr.ndim == 2 else arr.shape[2]
    if got != channels:
        raise DecodeError(f"{name}: decoded {got} channels, expected {channels}")
    if channels == 3:
        arr = cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)
    return arr


#: Lossless EXR compressions the writer offers. ZIP (the default) opens in every OpenEXR reader; ZSTD
#: (OpenEXR >= 3.5.0) measured about half the bytes and faster encode and decode on float32 depth and
#: Doppler (bench/format.py --exr-compression), but older readers cannot open it.
EXR_COMPRESSIONS = {"zip": OpenEXR.ZIP_COMPRESSION, "zstd": OpenEXR.ZSTD_COMPRESSION}


def encode_exr(img: np.ndarray, channel: str = "Z", compression: str = "zip") -> bytes:
    """(H, W) float32 -> single-channel float32 EXR, lossless (``compression`` in EXR_COMPRESSIONS).
    Refuses other dtypes: depth is never written as half float."""
    if img.dtype != np.float32 or img.ndim != 2:
        raise ValueError(f"EXR field must be (H, W) float32, got {img.shape} {img.dtype}")
    if compression not in EXR_COMPRESSIONS:
        raise ValueError(f"EXR compression {compression!r} not in {sorted(EXR_COMPRESSIONS)}")
    header = {"compression": EXR_COMPRESSIONS[compression], "type": OpenEXR.scanlineimage}
    buf = io.BytesIO()
    with OpenEXR.File(header, {channel: np.ascontiguousarray(img)}) as f:
        f.write(buf)
    return buf.getvalue()


def decode_exr(data: bytes, name: str, channel: str = "Z") -> np.ndarray:
    """Single-channel float32 EXR bytes -> (H, W) float32."""
    try:
        with OpenEXR.File(io.BytesIO(data)) as f:
            chans = f.channels()
            if channel not in chans:
                raise DecodeError(f"{name}: EXR has channels {sorted(chans)}, expected {channel!r}")
            px = np.array(chans[channel].pixels)
    except DecodeError:
        raise
    except Exception as e:  # OpenEXR raises its own error types for truncated data
        raise DecodeError(f"{name}: not a readable EXR ({e})") from e
    if px.dtype != np.float32:
        raise DecodeError(f"{name}: EXR pixel type {px.dtype}, expected float32")
    return px


def encode_npz(arrays: dict[str, np.ndarray]) -> bytes:
    """Dict of numeric arrays -> compressed npz bytes (object arrays refused)."""
    for k, a in arrays.items():
        if a.dtype == object:
            raise ValueError(f"npz member {k!r} is an object array; the format never pickles")
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def decode_npz(data: bytes, name: str) -> dict[str, np.ndarray]:
    """npz bytes -> dict of arrays, with ``allow_pickle=False``."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as e:
        raise DecodeError(f"{name}: not a readable npz without pickles ({e})") from e


def encode_json(obj) -> bytes:
    """JSON with sorted keys and no NaN (floats round-trip exactly through repr)."""
    return json.dumps(obj, sort_keys=True, allow_nan=False, separators=(",", ":")).encode()


def decode_json(data: bytes | memoryview, name: str) -> dict:
    try:
        return json.loads(bytes(data) if isinstance(data, memoryview) else data)
    except Exception as e:
        raise DecodeError(f"{name}: not valid JSON ({e})") from e
