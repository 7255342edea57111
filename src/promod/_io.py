"""Artifact I/O shared by every layer: atomic files and directories, strict JSON, TOML configs.

An artifact is built under a hidden temporary name beside its target and renamed into place, so
an interrupted run (an exception, Ctrl-C, SIGTERM through `terminate_as_interrupt`) leaves the
old artifact or the new one, never half of one, and no temporary behind. JSON is strict: NaN and
infinities are written as null. Errors are the caller's `PromodError` class, one line each.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import shutil
import signal
import sys
import threading
import tomllib
import uuid
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from promod.errors import ConfigError, PromodError

__all__ = [
    "atomic_dir",
    "atomic_file",
    "refuse_existing",
    "deferred_signals",
    "dumps_json",
    "exchange",
    "fsync_tree",
    "json_ready",
    "read_toml",
    "replace_dir",
    "terminate_as_interrupt",
    "validate_model",
    "write_atomic",
    "write_json",
]

M = TypeVar("M")
_SIGNALS = tuple(s for s in (getattr(signal, "SIGINT", None), getattr(signal, "SIGTERM", None)) if s)


# ----------------------------------------------------------------------------------- signals


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt as SIGINT does (main thread only).

    So a `kill` or `timeout` runs the same cleanup as Ctrl-C: the ``except BaseException``
    blocks that remove temporaries. The previous handler is restored on exit.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "SIGTERM"):
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block ends (a publish or a cleanup runs whole)."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


# ------------------------------------------------------------------------- atomic artifacts


def refuse_existing(
    path: str | os.PathLike[str],
    overwrite: bool,
    *,
    kind: str,
    is_kind: Callable[[Path], bool],
    error: type[PromodError],
) -> Path:
    """Check that an artifact may be written at `path` before any work; returns it as a Path.

    Raises `error` if `path` exists and `overwrite` is false ("pass overwrite=True"; the CLI says
    ``--overwrite``), or if it exists and is neither a `kind` (``is_kind(path)``) nor an empty
    directory: nothing else is ever replaced.
    """
    path = Path(path)
    if path.exists() or path.is_symlink():
        if not overwrite:
            raise error(f"{path}: already exists; pass overwrite=True to replace it")
        empty = path.is_dir() and not path.is_symlink() and not any(path.iterdir())
        if not (empty or is_kind(path)):
            raise error(f"{path}: exists and is not a {kind}; refusing to replace it")
    return path


def _tmp_name(path: Path) -> Path:
    return path.parent / f".{path.name}.tmp-{uuid.uuid4().hex[:12]}"


@contextmanager
def atomic_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Build a directory artifact: yields a fresh hidden sibling of `path` to fill.

    On a normal exit the temporary is flushed to disk and replaces `path` (see `replace_dir`);
    on any exception, KeyboardInterrupt included, it is removed and `path` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    try:
        tmp.mkdir()
        yield tmp
        fsync_tree(tmp)
        with deferred_signals():
            replace_dir(tmp, path)
    except BaseException:
        with deferred_signals():
            shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextmanager
def atomic_file(path: str | os.PathLike[str], mode: str = "w") -> Iterator[Any]:
    """Write a file artifact: yields an open file (`mode` "w" text UTF-8 or "wb") to fill.

    The file is a hidden temporary beside `path`, flushed and renamed over `path` on a normal
    exit, removed on any exception (KeyboardInterrupt included). Mode 0644: artifacts are shared.
    """
    if mode not in ("w", "wb"):
        raise ConfigError(f"atomic_file: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    try:
        text = {} if "b" in mode else {"encoding": "utf-8"}
        with open(tmp, "x" + mode.removeprefix("w"), **text) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        with deferred_signals():
            os.replace(tmp, path)
    except BaseException:
        with deferred_signals():
            tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write text (UTF-8) to `path` through a temporary file beside it and a rename."""
    with atomic_file(path, "w") as f:
        f.write(text)
    return Path(path)


def write_json(path: str | os.PathLike[str], data: Any, *, indent: int | None = 2, **kw: Any) -> Path:
    """Write `data` as strict JSON (NaN → null, see `dumps_json`) to `path`, atomically."""
    return write_atomic(path, dumps_json(data, indent=indent, **kw) + "\n")


def fsync_tree(root: str | os.PathLike[str]) -> None:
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


def replace_dir(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
    """Move directory src to dst, replacing a directory at dst atomically where the OS allows.

    One ``renameat2(RENAME_EXCHANGE)`` on Linux (glibc ≥ 2.28, most local file systems);
    elsewhere two renames, where a crash between them leaves the old directory at
    ``.NAME.old-XXXX`` beside the target.
    """
    src, dst = Path(src), Path(dst)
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


def exchange(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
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


# ------------------------------------------------------------------------------- strict JSON


def json_ready(data: Any) -> Any:
    """`data` with NaN and ±inf as None, numpy scalars and arrays as Python values, tuples and sets
    (sorted) as lists.

    Walks dicts (keys as str), lists, tuples and numpy arrays; other values pass unchanged (so
    `json.dumps` still rejects what it cannot write).
    """
    if isinstance(data, dict):
        return {(k if isinstance(k, str) else str(_scalar(k))): json_ready(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [json_ready(v) for v in data]
    if isinstance(data, (set, frozenset)):
        return [json_ready(v) for v in sorted(data)]
    if isinstance(data, np.ndarray):
        return json_ready(data.tolist())
    data = _scalar(data)
    if isinstance(data, float) and not math.isfinite(data):
        return None
    return data


def _scalar(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def dumps_json(data: Any, **kw: Any) -> str:
    """Strict JSON text of `data`: NaN and infinities become null (`json_ready`), never tokens."""
    return json.dumps(json_ready(data), allow_nan=False, **kw)


# -------------------------------------------------------------------------------- TOML files


def read_toml(path: str | os.PathLike[str], *, what: str = "config", error: type[PromodError] = ConfigError) -> dict:
    """The TOML file at `path` as a dict; `error` naming the file for an unreadable or bad file."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: cannot read {what}: not UTF-8 text ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: invalid TOML: {exc}") from None


def validate_model(
    model: type[M],
    data: Mapping[str, Any] | Any,
    where: str,
    *,
    error: type[PromodError] = ConfigError,
    all_errors: bool = False,
) -> M:
    """``model.model_validate(data)`` (a pydantic model), a failure as one `error` line.

    The line names `where` and the field: ``"{where}: field.sub: message"``; with `all_errors`
    every failing field with the value it got, else the first and a count of the others.
    """
    from pydantic import ValidationError

    if isinstance(data, model):
        return data
    try:
        return model.model_validate(data)  # type: ignore[attr-defined]
    except ValidationError as exc:
        errs = exc.errors()
        parts = []
        for err in errs if all_errors else errs[:1]:
            field = ".".join(str(x) for x in err["loc"]) or ("(top level)" if all_errors else "")
            msg = str(err["msg"]).removeprefix("Value error, ")
            got = f" (got {err['input']!r})" if all_errors and err["type"] != "missing" else ""
            parts.append(f"{field + ': ' if field else ''}{msg}{got}")
        more = f" (and {len(errs) - 1} more)" if not all_errors and len(errs) > 1 else ""
        raise error(f"{where}: " + "; ".join(parts) + more) from None
