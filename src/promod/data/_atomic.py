"""Publishing a directory atomically: flush it to disk, then rename it into place.

`replace_dir` swaps a new directory with an existing one in one ``renameat2(RENAME_EXCHANGE)``
on Linux (glibc ≥ 2.28, most local file systems); elsewhere it falls back to two renames, where
a crash between them leaves the old directory at ``.NAME.old-XXXX`` beside the target.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import sys
import uuid
from pathlib import Path

__all__ = ["exchange", "fsync_tree", "replace_dir"]


def fsync_tree(root: Path) -> None:
    """Flush every file and directory under root to disk (so the rename publishes whole data)."""
    for dirpath, _, files in os.walk(root):
        for name in files:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        _fsync_dir(dirpath)


def _fsync_dir(path: str | Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def replace_dir(src: Path, dst: Path) -> None:
    """Move directory src to dst, replacing a directory at dst atomically where the OS allows."""
    if not (dst.exists() or dst.is_symlink()):
        os.rename(src, dst)
    elif exchange(src, dst):  # src now holds the old directory
        shutil.rmtree(src, ignore_errors=True)
    else:
        old = dst.with_name(f".{dst.name}.old-{uuid.uuid4().hex[:12]}")
        os.rename(dst, old)
        os.rename(src, dst)
        shutil.rmtree(old, ignore_errors=True)
    _fsync_dir(dst.parent)


def exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0
