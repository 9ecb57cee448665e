"""Files from elsewhere (checkpoints, demonstrations, datasets), checked before anything is allocated.

A file can claim sizes it does not have: a safetensors header its own length, an
``.npy`` header any shape, a zip member any uncompressed size. These functions
read only the headers and check every claim against the file and a byte budget,
so that a crafted file fails with an ``UntrustedFileError`` saying what is wrong,
in bounded memory, before numpy, safetensors or zipfile allocate for it. Nothing
here unpickles: ``.npy`` headers are parsed by numpy's literal parser, object
arrays are refused.
"""

from __future__ import annotations

import json
import math
import os
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib import format as npy_format

from mtd_ros.wire.messages import MAX_DEPTH, _too_deep

MAX_JSON_BYTES = 4 << 20
"""a JSON side file (a checkpoint's config) larger than this is refused"""
MAX_SAFETENSORS_HEADER = 16 << 20
SAFETENSORS_DTYPES: dict[str, int] = {"F64": 8, "F32": 4, "F16": 2, "BF16": 2, "I64": 8, "I32": 4, "I16": 2,
                                      "I8": 1, "U8": 1, "BOOL": 1}


class UntrustedFileError(ValueError):
    """A file that is not what it claims to be, or larger than allowed; the text says which part."""


def _reject_constant(name: str) -> None:
    raise UntrustedFileError(f"non-finite number {name}")


def read_json(path: str | os.PathLike, max_bytes: int = MAX_JSON_BYTES, depth: int = 2 * MAX_DEPTH) -> Any:
    """A JSON file of at most ``max_bytes`` and ``depth`` levels, without NaN or Infinity."""
    path = Path(path)
    size = path.stat().st_size
    if size > max_bytes:
        raise UntrustedFileError(f"{path}: {size} bytes, more than the {max_bytes} accepted for a JSON file")
    text = path.read_bytes()
    if _too_deep(text, depth):
        raise UntrustedFileError(f"{path}: nested deeper than {depth} levels")
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except UntrustedFileError as exc:
        raise UntrustedFileError(f"{path}: {exc}") from None
    except (ValueError, RecursionError) as exc:
        raise UntrustedFileError(f"{path}: not valid JSON ({exc})") from None


def check_safetensors(path: str | os.PathLike, max_bytes: int) -> dict[str, tuple[str, tuple[int, ...]]]:
    """The tensors a safetensors file declares (name -> dtype, shape), every claim checked against the file."""
    path = Path(path)
    size = path.stat().st_size
    if size > max_bytes:
        raise UntrustedFileError(f"{path}: {size} bytes, more than the {max_bytes} accepted")
    with open(path, "rb") as f:
        head = f.read(8)
        if len(head) < 8:
            raise UntrustedFileError(f"{path}: truncated: no safetensors header")
        (n,) = struct.unpack("<Q", head)
        if n > MAX_SAFETENSORS_HEADER or 8 + n > size:
            raise UntrustedFileError(f"{path}: declares a {n}-byte header in a {size}-byte file")
        raw = f.read(n)
    if _too_deep(raw, 4):
        raise UntrustedFileError(f"{path}: its header is nested too deeply")
    try:
        header = json.loads(raw)
    except (ValueError, RecursionError) as exc:
        raise UntrustedFileError(f"{path}: its header is not valid JSON ({exc})") from None
    if not isinstance(header, dict):
        raise UntrustedFileError(f"{path}: its header is not a JSON object")
    data = size - 8 - n
    tensors: dict[str, tuple[str, tuple[int, ...]]] = {}
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        try:
            dtype, shape, (begin, end) = entry["dtype"], entry["shape"], entry["data_offsets"]
            if dtype not in SAFETENSORS_DTYPES:
                raise UntrustedFileError(f"{path}: tensor {name!r} has dtype {dtype!r}; accepted: "
                                         f"{', '.join(SAFETENSORS_DTYPES)}")
            if not all(isinstance(d, int) and d >= 0 for d in shape):
                raise UntrustedFileError(f"{path}: tensor {name!r} has shape {shape!r}")
            expected = math.prod(shape) * SAFETENSORS_DTYPES[dtype]
            if not (isinstance(begin, int) and isinstance(end, int) and 0 <= begin <= end <= data
                    and end - begin == expected):
                raise UntrustedFileError(f"{path}: tensor {name!r} ({dtype} {shape}) claims bytes {begin}..{end} "
                                         f"of {data}")
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, UntrustedFileError):
                raise
            raise UntrustedFileError(f"{path}: tensor {name!r} has a broken header entry ({exc!r})") from None
        tensors[name] = (dtype, tuple(shape))
    return tensors


def check_npz(path: str | os.PathLike, max_bytes: int) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
    """The arrays an ``.npz`` declares (name -> dtype, shape), checked before any is read.

    Every member must be an ``.npy`` whose header's shape and dtype account for its
    declared size; the declared sizes together must fit ``max_bytes`` (zipfile
    stops decompressing a member at its declared size, so this bounds a
    compression bomb); object dtypes (pickles) are refused.
    """
    path = Path(path)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise UntrustedFileError(f"{path}: not an .npz archive ({exc})") from None
    arrays: dict[str, tuple[np.dtype, tuple[int, ...]]] = {}
    with archive:
        members = archive.infolist()
        total = sum(m.file_size for m in members)
        if total > max_bytes:
            raise UntrustedFileError(f"{path}: its arrays declare {total} bytes, more than the {max_bytes} accepted")
        for member in members:
            if not member.filename.endswith(".npy"):
                raise UntrustedFileError(f"{path}: member {member.filename!r} is not an .npy array")
            try:
                with archive.open(member) as f:
                    version = npy_format.read_magic(f)
                    readers = {(1, 0): npy_format.read_array_header_1_0, (2, 0): npy_format.read_array_header_2_0}
                    if version not in readers:
                        raise ValueError(f".npy format version {version} is not accepted")
                    shape, _fortran, dtype = readers[version](f)
                    header = f.tell()
            except (ValueError, OSError, EOFError, zipfile.BadZipFile, SyntaxError) as exc:
                raise UntrustedFileError(f"{path}: {member.filename} has a broken header ({exc})") from None
            if dtype.hasobject:
                raise UntrustedFileError(f"{path}: {member.filename} holds Python objects (a pickle); refused")
            if math.prod(shape) * dtype.itemsize != member.file_size - header:
                raise UntrustedFileError(f"{path}: {member.filename} declares {dtype} {shape} but holds "
                                         f"{member.file_size - header} bytes")
            arrays[member.filename[:-4]] = (dtype, tuple(shape))
    return arrays
