"""Numba's on-disk cache, keyed on the whole package's source.

Numba's ``cache=True`` keys a compiled function on its own source file only. A kernel
that calls (and inlines) functions from other modules, or reads module-level tables,
keeps its old machine code after those change: editing ``curves.force_length`` left
``equilibrium_kernel`` returning the old force. For every function defined in this
package, the locators installed here add to numba's freshness stamp a hash of all the
package's Python sources and the versions of numba and MuJoCo (whose struct layout the
native callbacks compile in), so any edit recompiles every kernel once.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

from numba.core import caching

PACKAGE_DIR = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
    """SHA-256 of the package's ``.py`` and ``.npy`` files (paths and contents), numba and
    MuJoCo."""
    import mujoco
    import numba

    h = hashlib.sha256(f"numba {numba.__version__} mujoco {mujoco.__version__}".encode())
    # The .npy tables are read into module globals, which numba compiles in as constants.
    for path in sorted([*PACKAGE_DIR.rglob("*.py"), *PACKAGE_DIR.rglob("*.npy")]):
        h.update(str(path.relative_to(PACKAGE_DIR)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _in_package(py_file) -> bool:
    try:
        Path(py_file).resolve().relative_to(PACKAGE_DIR)
    except (ValueError, OSError):
        return False
    return True


class _PackageStamp:
    """Mixin: serve only this package's functions; stamp them with :func:`source_hash`."""

    @classmethod
    def from_function(cls, py_func, py_file):
        if not _in_package(py_file):
            return None
        return super().from_function(py_func, py_file)

    def get_source_stamp(self):
        return (super().get_source_stamp(), source_hash())


_BASES = (
    caching.UserProvidedCacheLocator,
    caching.InTreeCacheLocator,
    caching.UserWideCacheLocator,
)
LOCATORS = tuple(type(f"Package{b.__name__}", (_PackageStamp, b), {}) for b in _BASES)


def install() -> None:
    """Puts the package locators first in numba's list (idempotent)."""
    classes = caching.CacheImpl._locator_classes
    for locator in reversed(LOCATORS):
        if locator not in classes:
            classes.insert(0, locator)


# Every module that compiles a kernel imports this module first, so the locators are in
# place before any kernel is compiled, and importing the package alone costs no numba.
install()
