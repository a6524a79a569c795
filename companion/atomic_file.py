"""Atomic file replacement: a reader sees the old complete file or the new complete file.

One implementation for every output that must never be left half-written (summaries, truth
logs, mission files, campaign checkpoints): write a temporary file in the same directory, fsync
it, rename it over the target. On any failure the temporary file is removed, the old file is
untouched, and the ``OSError`` propagates for the caller to report.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path


def write_atomic(path: str | Path, data: str | bytes | Iterable[str]) -> None:
    """Replace ``path`` with ``data`` (text, bytes, or text chunks written in order)."""
    p = Path(path)
    directory = p.parent if str(p.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=str(directory))
    try:
        if isinstance(data, bytes):
            with os.fdopen(fd, "wb") as fb:
                fb.write(data)
                fb.flush()
                os.fsync(fb.fileno())
        else:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                for chunk in [data] if isinstance(data, str) else data:
                    fh.write(chunk)
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
