"""Content hashes of input files, for provenance in ``run.json`` and the resume fingerprint."""

from __future__ import annotations

import hashlib

_BLOCK = 1 << 20  # hashing block, 1 MiB


def sha256_file(path, *, block: int = _BLOCK) -> str:
    """SHA-256 of a file's content, read in ``block``-byte pieces (fast on multi-GB videos)."""
    digest = hashlib.sha256()
    buffer = bytearray(block)
    view = memoryview(buffer)
    with open(path, "rb", buffering=0) as f:
        while n := f.readinto(buffer):
            digest.update(view[:n])
    return digest.hexdigest()



__all__ = ["sha256_file"]
