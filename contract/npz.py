"""Reading the .npz files footprobe takes as input (terrains, DEMs, predictions), with one-line errors."""

from __future__ import annotations

import os
import zipfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

MAX_NPZ_BYTES = 4 << 30  # a 1 m terrain at 0.1 mm is 0.8 GB of float64


class NpzError(ValueError):
    """An input .npz that is missing, foreign or malformed; the message names the file and what it lacks."""


def read_npz(path: str | os.PathLike[str], required: Iterable[str], what: str) -> dict[str, np.ndarray]:
    """Every array of an .npz (no pickles), after checking it is one and has the `required` keys."""
    path = Path(path)
    need = list(required)
    if not path.is_file():
        raise NpzError(f"no {what} file {path}" + (" (it is a folder)" if path.is_dir() else ""))
    if not zipfile.is_zipfile(path):
        kind = "a .npy array" if path.read_bytes()[:6] == b"\x93NUMPY" else "not an .npz archive"
        raise NpzError(f"{path} is {kind}; a {what} .npz holds {', '.join(need)}")
    try:
        with zipfile.ZipFile(path) as archive:  # sizes from the archive's directory, before anything is unpacked
            size = sum(info.file_size for info in archive.infolist())
            # and from each array's own header: the directory can say 726 bytes where the header says 8 TiB
            size = max(size, sum(_array_bytes(archive, info) for info in archive.infolist()))
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise NpzError(f"{path} is not a readable {what} .npz: {exc}") from None
    if size > MAX_NPZ_BYTES:
        raise NpzError(f"{path} unpacks to {size / 2**30:.1f} GiB; a {what} file is at most "
                       f"{MAX_NPZ_BYTES / 2**30:.0f} GiB")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise NpzError(f"{path} is not a readable {what} .npz: {exc}") from None
    missing = [k for k in need if k not in arrays]
    if missing:
        raise NpzError(f"{path} is not a {what}: it has no {', '.join(missing)} "
                       f"(it has {', '.join(arrays) or 'nothing'})")
    return arrays


def scalar(arrays: dict[str, np.ndarray], key: str, path: str | os.PathLike[str]) -> float:
    """A finite float stored as a 0-d (or one-element) array."""
    value = np.asarray(arrays[key])
    if value.size != 1 or value.dtype.kind not in "iuf":
        raise NpzError(f"{path}: {key} must be one number, got an array of shape {value.shape} ({value.dtype})")
    number = float(value.reshape(()))
    if not np.isfinite(number):
        raise NpzError(f"{path}: {key} is {number}")
    return number


def grid(arrays: dict[str, np.ndarray], key: str, path: str | os.PathLike[str], min_side: int = 1) -> np.ndarray:
    """A 2-D float grid of at least `min_side` cells a side."""
    value = np.asarray(arrays[key])
    if value.ndim != 2 or min(value.shape) < min_side or value.dtype.kind not in "iufb":
        raise NpzError(f"{path}: {key} must be a 2-D numeric grid of at least {min_side} x {min_side}, "
                       f"got shape {value.shape} ({value.dtype})")
    return value.astype(np.float64)


def _array_bytes(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> int:
    """The bytes the .npy member says its array holds (shape x item size), read from its header alone."""
    from numpy.lib import format as npy

    with archive.open(info) as f:
        major, _ = npy.read_magic(f)
        read = npy.read_array_header_1_0 if major == 1 else npy.read_array_header_2_0  # 3.0 differs in encoding
        shape, _, dtype = read(f, max_header_size=10_000)
    return int(np.prod(shape, dtype=object)) * max(dtype.itemsize, 1)
