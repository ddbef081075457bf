"""Writes that never leave a corrupt file: write a temporary sibling, then rename over."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path


def atomic_writer(path, write_fn, tmp=None, before_replace=None) -> Path:
    """write_fn(tmp_path) writes the whole file; it is then renamed to path.

    A reader never sees a half-written file, and a failed write leaves any previous file
    untouched (the temporary is removed). `tmp` names the temporary (default: a fresh
    hidden sibling); `before_replace(tmp)` runs between the write and the rename.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    if tmp is None:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=str(folder))
        os.close(fd)
    try:
        write_fn(tmp)
        os.chmod(tmp, 0o666 & ~_umask())   # mkstemp makes 0600; a new file honours the umask
        if before_replace is not None:
            before_replace(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def _umask() -> int:
    """The process umask, read without changing it (os.umask would race with other threads)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    return 0o022


def atomic_write_bytes(path, data: bytes) -> Path:
    return atomic_writer(path, lambda tmp: Path(tmp).write_bytes(data))


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())
