"""Numba's on-disk cache, kept honest across files.

Numba checks only the file of a cached function, but a kernel carries the compiled code of the functions it
calls in other files and the module globals it read (`law` in control/ftc.py inlines control/model.py's
functions; the estimators' kernels too). `drop_stale_cache` runs when a kernel module is imported, before
anything is compiled or loaded: when any of the sources compiled into a module changed since its cache was
written, that module's cached code is dropped and recompiles, so an edit never runs stale.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path


def cache_dir_of(fn) -> Path:
    """Where Numba caches the functions of `fn`'s file: its `__pycache__`, NUMBA_CACHE_DIR or the user's cache."""
    from numba.core.caching import FunctionCache

    return Path(FunctionCache(fn).cache_path)


def drop_stale_cache(cache: Path, stem: str, sources: tuple[Path, ...]) -> bool:
    """Drop module `stem`'s cached code in `cache` when any of `sources` changed since it was written.
    True when it dropped; a cache it cannot write is left to Numba."""
    digest = hashlib.sha1(b"".join(path.read_bytes() for path in sources)).hexdigest()
    stamp = cache / f"{stem}.sources.sha1"
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        for entry in cache.glob(f"{stem}.*.nb[ic]"):
            entry.unlink(missing_ok=True)
        cache.mkdir(parents=True, exist_ok=True)
        partial = cache / f"{stamp.name}.{os.getpid()}"
        partial.write_text(digest)
        os.replace(partial, stamp)
    except OSError:
        return False
    return True
