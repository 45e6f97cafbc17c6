"""Stale compiled kernels are dropped: numba's ``cache=True`` keys a compiled function by the stamp of its
own source file only, so a kernel that calls kernels of other files (the servo tick calls the kinematics,
the plant's step calls iso6358) would keep running their old code after they change. The package keeps
one stamp over all its source files that define compiled functions, beside the caches, and removes
every cached kernel of the package when any of those files changed; numba then compiles afresh.

Only public file operations: nothing of numba's cache machinery is touched. A package installed where
it cannot write keeps its caches as they are (numba itself cannot write there either)."""

from __future__ import annotations

import hashlib
from pathlib import Path

STAMP_NAME = "numba-sources.sha256"


def kernel_sources(package_dir: Path) -> list[Path]:
    """The package's source files that define compiled functions (they mention ``njit``)."""
    return [p for p in sorted(package_dir.rglob("*.py")) if "njit" in p.read_text(encoding="utf-8", errors="replace")]


def sources_digest(package_dir: Path) -> str:
    h = hashlib.sha256()
    for p in kernel_sources(package_dir):
        h.update(p.relative_to(package_dir).as_posix().encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def drop_stale_kernel_caches(package_dir: Path) -> bool:
    """Remove the package's cached kernels (``__pycache__/*.nbi``, ``*.nbc``) if its compiled sources
    changed since the stamp was written; write the stamp. True if the caches were dropped."""
    stamp = package_dir / "__pycache__" / STAMP_NAME
    digest = sources_digest(package_dir)
    try:
        if stamp.read_text().strip() == digest:
            return False
    except OSError:
        pass
    try:
        for pattern in ("*.nbi", "*.nbc"):
            for f in package_dir.rglob(f"__pycache__/{pattern}"):
                f.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest + "\n")
    except OSError:  # a read-only installation: nothing to drop, nothing to write
        return False
    return True
