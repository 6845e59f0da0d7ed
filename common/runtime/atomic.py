"""A file written whole or not at all: what a process resumes from after a restart (its checkpoint).
It is written beside its place and renamed over it, so a kill mid-write leaves the previous one; a
write that fails (the disk is full) leaves the previous one too, and no half-written file taking the
space the recordings need."""

from __future__ import annotations

import os
from pathlib import Path
from typing import BinaryIO, Callable


def replace_whole(path: Path, write: Callable[[BinaryIO], None]) -> None:
    """`write(f)` into `<path>.tmp`, then rename it to `path`; OSError (the partial file removed)
    when it does not fit."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
