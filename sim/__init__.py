"""subeps plant: vehicle files, models, integrators, sensors, casualties.

The on-disk numba cache of the plant's kernels is stamped with every module of this package,
not just the kernel's own file: numba checks only that file, but the vehicle kernel inlines the
component physics of other modules (a change there must invalidate it too).
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

from numba.core import caching

_ROOT = Path(__file__).resolve().parent


@functools.cache
def _sources_stamp() -> str:
    h = hashlib.sha256()
    for f in sorted(_ROOT.rglob("*.py")):
        h.update(str(f.relative_to(_ROOT)).encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


class _PlantCacheLocator(caching.InTreeCacheLocator):
    @classmethod
    def from_function(cls, py_func, py_file):
        if _ROOT not in Path(py_file).resolve().parents:
            return None
        return super().from_function(py_func, py_file)

    def get_source_stamp(self):
        return _sources_stamp()


if _PlantCacheLocator not in caching.CacheImpl._locator_classes:
    caching.CacheImpl._locator_classes.insert(1, _PlantCacheLocator)
