"""Writing outputs safely: check before work starts, never leave a half-written file behind."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from mmhri.errors import MmhriError


def check_writable_file(path: str | Path) -> Path:
    """Fail now (one line) if `path` cannot be created or replaced."""
    path = Path(path)
    if path.is_dir():
        raise MmhriError(f"{path}: is a directory, expected a file path")
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise MmhriError(f"{path}: exists and is not a regular file (a link, FIFO or device); refusing to replace it")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise MmhriError(f"{path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise MmhriError(f"{path}: not writable")
    return path


def check_writable_dir(path: str | Path) -> Path:
    """Create `path` if needed; fail now (one line) if it cannot hold new files."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise MmhriError(f"{path}: exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise MmhriError(f"{path}: cannot create directory ({e.strerror})") from None
    if not os.access(path, os.W_OK):
        raise MmhriError(f"{path}: not writable")
    return path


def current_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_output(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path`, on error it is removed.

    An existing file at `path` is kept intact until the new one is complete.
    """
    path = check_writable_file(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix, dir=path.parent)
    os.fchmod(fd, 0o666 & ~current_umask())  # as open() would have made it, not mkstemp's 0600
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        tmp_path.unlink(missing_ok=True)
