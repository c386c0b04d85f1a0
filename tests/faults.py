"""Fault injection for the fault tests: damaged files, a full disk, an unwritable folder."""

import errno
import io
import json
import os
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / "docs" / "data"
HEEL_TOE = DATA / "heel_toe_0.9.npz"
"""A shipped optimal solution that passes verification."""
FLAT_FOOT = DATA / "flat_foot_0.9.npz"
"""A shipped infeasible solution (the gait at its certified λ*) that passes verification."""


def truncate(path: Path, keep: int) -> Path:
    """Cut ``path`` to its first ``keep`` bytes (an interrupted copy or write)."""
    path.write_bytes(path.read_bytes()[:keep])
    return path


def flip_byte(path: Path, fraction: float = 0.5) -> Path:
    """Invert the byte at ``fraction`` of ``path`` (silent damage of the same size)."""
    data = bytearray(path.read_bytes())
    data[int(fraction * (len(data) - 1))] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


def edit_npz(src: Path, dst: Path, drop=(), meta=None, arrays=None, raw_meta=None) -> Path:
    """Copy the archive ``src`` to ``dst`` with arrays dropped or changed, metadata edited.

    Args:
        drop: names of the arrays to leave out.
        meta: a function editing the decoded metadata in place.
        arrays: a function editing the dict of arrays in place.
        raw_meta: text that replaces the metadata (garbled JSON).
    """
    with np.load(src, allow_pickle=False) as data:
        content = {k: data[k] for k in data.files if k not in drop}
    if meta is not None:
        decoded = json.loads(str(content["meta"]))
        meta(decoded)
        content["meta"] = np.array(json.dumps(decoded))
    if raw_meta is not None:
        content["meta"] = np.array(raw_meta)
    if arrays is not None:
        arrays(content)
    np.savez_compressed(dst, **content)
    return dst


def full_disk(monkeypatch, after: int = 4096) -> None:
    """Make numpy's archive writer fill the disk after ``after`` bytes (``ENOSPC``).

    The bytes before the fault reach the file, as a real full disk leaves them.
    """
    real = np.savez_compressed

    def write(file, *args, **kwargs):
        buffer = io.BytesIO()
        real(buffer, *args, **kwargs)
        file.write(buffer.getvalue()[:after])
        file.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(np, "savez_compressed", write)


def unwritable(monkeypatch, folder: Path) -> None:
    """Refuse ``os.open`` for writing under ``folder`` with ``EACCES``.

    How a read-only folder answers the kernel cache's first write (its lock file, created
    with ``os.open``); the tests may run as root, whom ``chmod`` does not stop.
    """
    real_open = os.open

    def guarded(path, flags, *args, **kwargs):
        if Path(path).resolve().is_relative_to(folder.resolve()) and \
                flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", guarded)


def listing(folder: Path) -> dict[str, int]:
    """The files of ``folder`` (recursively, hidden ones too) and their sizes."""
    return {str(p.relative_to(folder)): p.stat().st_size for p in sorted(folder.rglob("*"))
            if p.is_file()}
