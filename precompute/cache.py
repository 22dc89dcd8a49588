"""User cache directory and atomic file writes, shared by the table bake and the SRBF fit cache.

The directory is, in order: the path handed in by the caller (the add-on passes
``bpy.utils.extension_path_user``), ``$HAIR_LOOKDEV_CACHE``, then ``~/.cache/hair_lookdev``.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import secrets


class CacheError(OSError):
    """The cache directory cannot be used (read-only, full, missing)."""


def cache_dir(path: str | None = None) -> str:
    path = path or os.environ.get("HAIR_LOOKDEV_CACHE") or os.path.join(
        os.path.expanduser("~"), ".cache", "hair_lookdev")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise CacheError(f"cannot create the cache directory {path!r}: {e.strerror}. "
                         "Point HAIR_LOOKDEV_CACHE at a writable folder.") from e
    return path


def content_hash(*parts) -> str:
    """SHA-256 over bytes, strings and arrays (by dtype, shape and raw bytes)."""
    h = hashlib.sha256()
    for p in parts:
        if hasattr(p, "tobytes"):
            h.update(str(p.dtype).encode()); h.update(str(p.shape).encode()); h.update(p.tobytes())
        elif isinstance(p, bytes):
            h.update(p)
        else:
            h.update(repr(p).encode())
        h.update(b"\0")
    return h.hexdigest()


@contextlib.contextmanager
def atomic_path(path: str, suffix: str = ""):
    """Yield a temporary path beside ``path``; rename it over ``path`` only if the block succeeds.

    ``suffix`` keeps the extension writers look at (OpenEXR wants '.exr').  The file is made with mode
    0666 less the umask, as ``open`` makes a new file (so a shared farm's group or others can read the
    frames and caches, and writing over a file gives it the umask's mode, not 0600).
    """
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".tmp_{secrets.token_hex(8)}{suffix}")
    try:
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    except OSError as e:
        raise CacheError(f"cannot write into {folder!r}: {e.strerror}. "
                         "Choose a writable folder.") from e
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def write_bytes_atomic(path: str, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
