"""Atomic file writes and content hashing shared by every batch job.

Every file a batch job produces goes through these helpers so that an interrupted run never
leaves a truncated file behind: data is written to a temporary file in the same directory and
moved into place with ``os.replace`` (atomic on POSIX).
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import itertools
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _umask() -> int:
    # os.umask can only be read by setting it; done once, before any worker threads start.
    global _UMASK
    if _UMASK is None:
        _UMASK = os.umask(0o022)
        os.umask(_UMASK)
    return _UMASK


_UMASK: int | None = None


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` via a temporary file and ``os.replace``.

    ``fsync=False`` is for files inside an :func:`atomic_directory` scratch folder, whose rename
    is the commit point; syncing each of an object's dozens of hull files would dominate build time.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; the file should be a normal one
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with _suppress_oserror():
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str, *, fsync: bool = True) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"), fsync=fsync)


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    # sort_keys + fixed separators: the same object always gives the same bytes.
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


# PNG metadata without the matplotlib version string, so figures depend only on the data.
_PNG_METADATA = {"Software": None}


def save_figure(fig: Figure, path: str | os.PathLike, *, dpi: int = 120) -> Path:
    """Render a pyplot-free matplotlib ``Figure`` on an Agg canvas and write it atomically as a
    PNG; matplotlib is imported here, not with this module."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata=_PNG_METADATA)
    return atomic_write_bytes(path, buf.getvalue())


def to_jsonable(obj: Any) -> Any:
    """Convert numpy types, dataclasses, paths and tuples to plain JSON; NaN/inf become None.

    ``json.dumps`` would write NaN as a bare ``NaN`` token, which is not JSON and breaks
    strict readers (``jq``, browsers), so missing numbers are ``null``.
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer | int):
        return int(obj)
    if isinstance(obj, np.floating | float):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"to_jsonable: cannot serialise {type(obj).__name__} value {obj!r}")


def read_json(path: str | os.PathLike) -> Any:
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: file not found") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: invalid JSON ({e})") from None


_SCRATCH_NUMBERS = itertools.count()  # this process's scratch folders, for unique names


@contextmanager
def atomic_directory(final: str | os.PathLike) -> Iterator[Path]:
    """Yield a scratch directory that replaces ``final`` only if the block succeeds.

    A half-built directory is never visible under ``final``; on error the scratch is removed.
    The scratch is ``.<name>.<pid>.<n>.tmp`` beside ``final``, made with the process's umask
    (mkdtemp only after a name clash: its random name and the chmod it needs would be paid on
    every datagen object).
    """
    final = Path(final)
    tmp = final.parent / f".{final.name}.{os.getpid()}.{next(_SCRATCH_NUMBERS)}.tmp"
    try:
        os.mkdir(tmp)
    except FileNotFoundError:
        final.parent.mkdir(parents=True, exist_ok=True)
        os.mkdir(tmp)
    except FileExistsError:  # left by a killed process that had this pid
        tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.", suffix=".tmp"))
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700: others could not read a dataset
    published = False
    try:
        yield tmp
        try:
            os.replace(tmp, final)
        except OSError as e:
            if e.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
            shutil.rmtree(final)  # the folder being replaced
            os.replace(tmp, final)
        published = True
    finally:
        if not published:
            shutil.rmtree(tmp, ignore_errors=True)


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    # os.read on a raw descriptor: a buffered file object costs more than hashing a small file.
    h = hashlib.sha256()
    fd = os.open(path, os.O_RDONLY)
    try:
        while block := os.read(fd, chunk):
            h.update(block)
    finally:
        os.close(fd)
    return h.hexdigest()


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def derive_seed(*parts: object) -> int:
    """A 63-bit seed from any printable parts, stable across processes and Python versions.

    ``hash()`` is salted per process, so per-item seeds are derived from SHA-256 instead; this
    lets parallel workers produce exactly what a serial run produces.
    """
    digest = hashlib.sha256("\x1f".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


@contextmanager
def _suppress_oserror() -> Iterator[None]:
    try:
        yield
    except OSError:
        pass
