"""Checks on an untrusted HDF5 episode, made before any of its data is read.

HDF5 allocates whatever a file declares. A sparse dataset of 2^40 float64 (chunks never
written, a few hundred bytes on disk) asks for 8 TiB when read; a chunk of a compressed
dataset is inflated whole, however few elements are asked for; and a variable-length
element whose 4-byte length is patched makes HDF5 allocate and zero up to 4 GiB before it
notices that the heap object behind it is smaller. A link or a dataset's storage can also
point outside the file. So the reader asks here first: each function returns the reason a
dataset must not be read (for `EpisodeError`), or None. The limits are in `schema`.
"""

from __future__ import annotations

import math

import h5py
import numpy as np

from robograsp.data.schema import MAX_DATASET_BYTES

_MIB = 2**20
# A vlen element on disk: 4-byte length, heap collection address (2, 4 or 8 bytes), 4-byte
# object index.
_MIN_VLEN_DESCRIPTOR, _MAX_VLEN_DESCRIPTOR = 10, 16


def _mib(n: int) -> str:
    return f"{n / _MIB:.1f} MiB" if n < 2**40 else f"{n / 2**40:.1f} TiB"


def link_problem(file: h5py.File, key: str) -> str | None:
    """Why the path `key` may not be followed (a soft or external link on the way)."""
    parts = key.strip("/").split("/")
    for i in range(1, len(parts) + 1):
        sub = "/".join(parts[:i])
        link = file.get(sub, getlink=True)
        if link is None:
            return None  # absent: the caller reports it as missing
        if not isinstance(link, h5py.HardLink):
            return f"{sub!r} is a {type(link).__name__}; an episode holds its own data"
    return None


def storage_problem(ds: h5py.Dataset, key: str) -> str | None:
    """Why `ds`'s storage may not be read: outside the file, or chunks over the limit."""
    if ds.is_virtual:
        return f"dataset {key!r} is virtual (mapped from other files); not an episode's"
    if ds.external:
        return f"dataset {key!r} keeps its data in external files; not an episode's"
    if ds.shape is None:
        return f"dataset {key!r} has no dataspace"
    if ds.chunks is not None:
        chunk = math.prod(ds.chunks) * ds.id.get_type().get_size()
        if chunk > MAX_DATASET_BYTES:  # HDF5 reads (and inflates) a chunk whole
            return (f"dataset {key!r} has chunks of {_mib(chunk)}, over the "
                    f"{_mib(MAX_DATASET_BYTES)} read limit")
    return None


def _shape_text(want: tuple[int | None, ...]) -> str:
    if all(w is not None for w in want):
        return str(tuple(want))
    return "(" + ", ".join("T" if w is None else str(w) for w in want) + ")"


def numeric_problem(ds: h5py.Dataset, key: str, want: tuple[int | None, ...] | None,
                    n_steps: int | None) -> str | None:
    """Why numeric dataset `ds` must not be read whole.

    want: its schema shape, None for an unknown T or a dataset the schema does not name
    (then only the size limit applies); n_steps: T, for the message.
    """
    problem = storage_problem(ds, key)
    if problem:
        return problem
    if ds.dtype.kind not in "biuf":  # vlen, strings, compounds: no schema array is one
        return f"{key}: dtype {ds.dtype}, expected float64"
    shape = tuple(ds.shape)
    if want is not None and (len(shape) != len(want) or any(
            w is not None and s != w for s, w in zip(shape, want))):
        steps = f" (T={n_steps})" if n_steps is not None else ""
        return f"{key}: shape {shape}, expected {_shape_text(want)}{steps}"
    nbytes = math.prod(shape) * ds.dtype.itemsize
    if nbytes > MAX_DATASET_BYTES:
        return (f"{key}: shape {shape} would need {_mib(nbytes)} in memory, over the "
                f"{_mib(MAX_DATASET_BYTES)} read limit")
    return None


def frames_problem(ds: h5py.Dataset, key: str) -> str | None:
    """Why image dataset `ds` cannot be read frame by frame with `frame_length` first."""
    problem = storage_problem(ds, key)
    if problem:
        return problem
    if h5py.check_vlen_dtype(ds.dtype) != np.dtype(np.uint8) or ds.ndim != 1:
        return (f"dataset {key!r} is {ds.dtype} {ds.shape}, expected variable-length uint8 "
                "(T,), one JPEG per step")
    if ds.chunks is None or ds.id.get_create_plist().get_nfilters():
        return (f"dataset {key!r} is {'filtered' if ds.chunks else 'not chunked'}; frames are "
                "stored chunked without filters, as the writer stores them")
    return None


def frame_length(ds: h5py.Dataset, index: int) -> int:
    """Bytes of element `index` (0 <= index < len) of a `frames_problem`-free dataset, read
    from its on-disk descriptor without reading the element. ValueError if malformed."""
    (per_chunk,) = ds.chunks
    start = index - index % per_chunk
    info = ds.id.get_chunk_info_by_coord((start,))
    if info.byte_offset is None:
        return 0  # never written: the fill value, an empty sequence
    size, rest = divmod(info.size, per_chunk)
    if rest or not _MIN_VLEN_DESCRIPTOR <= size <= _MAX_VLEN_DESCRIPTOR:
        raise ValueError(f"chunk at element {start} is {info.size} bytes, not {per_chunk} "
                         "variable-length descriptors")
    _, raw = ds.id.read_direct_chunk((start,))
    at = (index - start) * size
    return int.from_bytes(bytes(raw[at:at + 4]), "little")
