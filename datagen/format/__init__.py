"""Shard format v2 (reads v1 and v2; see docs/format.md): spec, validated samples, writer, reader, index."""

from .reader import Clip, FormatError, iter_clips, read_shards
from .sample import ClipSample, FrameSample, SampleError, Tracks, mask_bits
from .spec import (
    CONVENTIONS,
    FORMAT_VERSION,
    MASK_DYNAMIC,
    MASK_IMAGE_INVALID,
    MASK_SKY,
    MASK_VALID,
    READABLE_FORMAT_VERSIONS,
    Coverage,
    QuantityCoverage,
    make_key,
    parse_key,
    sanitize_name,
)
from .writer import SceneWriter, ShardInfo

__all__ = [
    "Clip",
    "FormatError",
    "mask_bits",
    "iter_clips",
    "read_shards",
    "ClipSample",
    "FrameSample",
    "SampleError",
    "Tracks",
    "CONVENTIONS",
    "FORMAT_VERSION",
    "READABLE_FORMAT_VERSIONS",
    "MASK_DYNAMIC",
    "MASK_IMAGE_INVALID",
    "MASK_SKY",
    "MASK_VALID",
    "Coverage",
    "QuantityCoverage",
    "make_key",
    "parse_key",
    "sanitize_name",
    "SceneWriter",
    "ShardInfo",
]
