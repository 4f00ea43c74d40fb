"""Content digests: what a value *is*, hashed, so a stored result can tell whether its inputs
changed. Dataclasses, dicts, sequences, sets, numpy arrays and scalars are hashed by
content, in a fixed order (a set's members by their own digests, sorted: a set's iteration
order, and so its repr, changes from one process to the next with Python's string hashing);
a field named ``path`` (where a scene file lives, not what it is) is skipped.
Used by the cache's stale check (`bake.pipeline.fingerprint`) and the report's reference key.
"""

from __future__ import annotations

import hashlib
from dataclasses import fields, is_dataclass

import numpy as np


def feed(h, value) -> None:
    """Add `value` to the hash object `h` (hashlib), by content."""
    if is_dataclass(value) and not isinstance(value, type):
        h.update(type(value).__name__.encode())
        for f in fields(value):
            if f.name == "path":
                continue  # where the scene lives is not what it is
            h.update(f.name.encode())
            feed(h, getattr(value, f.name))
    elif isinstance(value, dict):
        h.update(b"{")
        for k in sorted(value, key=str):
            h.update(str(k).encode())
            feed(h, value[k])
        h.update(b"}")
    elif isinstance(value, (list, tuple)):
        h.update(b"[")
        for v in value:
            feed(h, v)
        h.update(b"]")
    elif isinstance(value, (set, frozenset)):
        h.update(b"(")
        for member in sorted(digest(v) for v in value):
            h.update(member.encode())
        h.update(b")")
    elif isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    else:
        h.update(repr(value).encode())


def digest(value) -> str:
    """Hex sha256 of `value` by content (16 hex digits: a key, not a signature)."""
    h = hashlib.sha256()
    feed(h, value)
    return h.hexdigest()[:16]
