"""The robot's capsule covers and self pairs, kept on disk between loads.

Fitting covers to mesh and box geoms and finding the self pairs that touch by construction take most of
``load_robot``'s time on a robot with mesh collisions (Menagerie's Kinova Gen3 with the LEAP hand: about 3.5 s on a
2-core CPU, 0.5 s from the cache). Both are pure functions of the model's content, so their results are cached under
``$XDG_CACHE_HOME/camp_warp/covers`` (default ``~/.cache``), one file per geom cover and one per robot's self pairs
(``CAMP_WARP_COVER_CACHE=DIR`` puts it in DIR instead, ``=0`` turns it off). A key is the SHA-256 of the inputs (a
geom's type and size, or its mesh vertices; the kinematic tree, capsules, joint ranges, excludes and seed for the
self pairs) and of the source of the code that computes them, so an edit of that code, or of a geom by 1 %, misses
the cache. A cache that cannot be written (a read-only home) is skipped, and a file that cannot be read is computed
again.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

LOG = logging.getLogger("camp_warp")

# The modules whose code decides a cover or the self pairs: any edit of them invalidates every entry.
_CODE = ("capsules.py", "geometry.py", "robot.py", "cover_cache.py")


def folder() -> Path | None:
    """Where the cache lives, or None where it is turned off."""
    setting = os.environ.get("CAMP_WARP_COVER_CACHE", "")
    if setting == "0":
        return None
    if setting:
        return Path(setting)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "camp_warp" / "covers"


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in _CODE:
        h.update(name.encode())
        h.update((here / name).read_bytes())
    return h.hexdigest()


def key(*parts) -> str:
    """SHA-256 of the code version and ``parts`` (arrays by dtype, shape and bytes; anything else by repr)."""
    h = hashlib.sha256(code_version().encode())
    for p in parts:
        if isinstance(p, np.ndarray):
            a = np.ascontiguousarray(p)
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        else:
            h.update(repr(p).encode())
        h.update(b"|")
    return h.hexdigest()


def load(kind: str, k: str) -> dict[str, np.ndarray] | None:
    base = folder()
    if base is None:
        return None
    path = base / f"{kind}-{k}.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return {name: z[name] for name in z.files}
    except (OSError, ValueError, EOFError) as e:   # truncated or foreign: computed again (and rewritten)
        LOG.debug("cover cache: %s unreadable (%s), computing it again", path, e)
        return None


def store(kind: str, k: str, arrays: dict[str, np.ndarray]) -> None:
    base = folder()
    if base is None:
        return
    tmp = None
    try:
        base.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=base, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, base / f"{kind}-{k}.npz")     # whole or not at all, also with loads running beside it
        tmp = None
    except OSError as e:
        LOG.debug("cover cache: cannot write under %s (%s); not cached", base, e)
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def cached_cover(memo: dict, kind: str, data: np.ndarray, compute) -> tuple[list, float]:
    """The capsules covering one geom and their volume over the geom's: from this load's ``memo``, else from the
    cache on disk, else ``compute()``d (``(shapes, ratio)``) and stored in both."""
    from camp_warp.capsules import CapsuleShape

    k = key(kind, data)
    if k not in memo:
        hit = load("cover", k)
        if hit is not None:
            memo[k] = ([CapsuleShape(a, b, float(r)) for a, b, r in zip(hit["p0"], hit["p1"], hit["radius"])],
                       float(hit["ratio"]))
        else:
            shapes, ratio = compute()
            memo[k] = (shapes, float(ratio))
            store("cover", k, {"p0": np.array([s.p0 for s in shapes], float).reshape(-1, 3),
                               "p1": np.array([s.p1 for s in shapes], float).reshape(-1, 3),
                               "radius": np.array([s.radius for s in shapes], float),
                               "ratio": np.array(ratio)})
    return memo[k]
