"""Writing output files: whole or not at all, with the permissions a user expects.

Every file the tools write (caches, images, reports, plots) goes through `atomic_write`: the
content is written to a temporary file beside the target, flushed to disk, and renamed over
the target, so a crash or an error leaves either the old file or none, never half of one.
The temporary file is created with mode 0666 less the umask (as `open` would), not 0600 as
`tempfile.mkstemp` does, so outputs are ordinary files (0644 under a 022 umask).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path


def atomic_write(path, write: Callable[[str], None]) -> None:
    """Write `path` through `write(tmp)`, which must create the file named `tmp` (a str keeping the
    target's suffix, for writers that choose a format by it); then fsync and rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{secrets.token_hex(4)}.tmp{path.suffix}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    os.close(fd)
    try:
        write(str(tmp))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:  # make the rename itself durable; not possible everywhere (e.g. Windows)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
