"""What a trial record says of its provenance: the hash of the planner's code, of its scene, of its settings; and
which records a changed scene or setting makes stale."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

import camp_warp as cw


PACKAGES = ("camp_warp", "camp_warp.kernels", "camp_warp.robots", "camp_warp.scenes")
CODE_FILES = (".py", ".xml")


def code_hash(root: Path | None = None) -> str:
    """The first 12 hex digits of a sha256 over the planner's source files (every ``*.py`` and ``*.xml``, with their
    paths): which code planned a trial, on machines that have the package but no git history. By default the files
    of ``camp_warp`` and its subpackages, each named by its package, so that an editable install (where the
    kernels, robots and scenes lie beside the package) and an installed copy give the same hash; else those under
    ``root``."""
    import hashlib
    import importlib

    if root is not None:
        trees = {"": Path(root)}
    else:
        trees = {name: Path(importlib.import_module(name).__file__).parent.resolve() for name in PACKAGES}
    h = hashlib.sha256()
    for name, tree in trees.items():
        inner = [t for t in trees.values() if t != tree and t.is_relative_to(tree)]   # another package's files
        for f in sorted(tree.rglob("*")):
            if (f.suffix in CODE_FILES and f.is_file() and "__pycache__" not in f.parts
                    and not any(f.resolve().is_relative_to(t) for t in inner)):
                h.update(f"{name}/{f.relative_to(tree).as_posix()}".encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def setup_hash(scene) -> str:
    """sha256 (hex) of a scene's start, goal and witness, rounded to 1e-9 rad: what ``obstacle_hash`` leaves out. The
    goal comes from IK, which a change far below a millimetre in its targets can move by milliradians."""
    import hashlib

    q = np.concatenate([scene.q_start, scene.q_goal] + ([] if scene.witness is None else [scene.witness]))
    return hashlib.sha256(np.round(q.astype(float), 9).tobytes()).hexdigest()


def scenes_digest(scenes) -> str:
    """sha256 (hex) over the ``obstacle_hash`` and ``setup_hash`` of a batch's scenes, in order: the scenes a
    throughput record was planned on."""
    import hashlib

    h = hashlib.sha256()
    for scene in scenes:
        h.update(f"{scene.obstacle_hash()} {setup_hash(scene)}\n".encode())
    return h.hexdigest()


class SceneHashes:
    """``Scene.obstacle_hash()`` (calling it) and ``setup_hash`` (``setup``) of the scenes ``make_scene`` builds now,
    and the scenes themselves (``scene``, which a run then plans): each built once per (task, seed)."""

    def __init__(self, robot):
        self.robot = robot
        self._scenes: dict[tuple[str, int], object] = {}
        self._hashes: dict[tuple[str, int], tuple[str, str]] = {}

    def scene(self, task: str, seed: int):
        if (task, seed) not in self._scenes:
            self._scenes[(task, seed)] = cw.make_scene(task, seed, robot=self.robot)
        return self._scenes[(task, seed)]

    def _both(self, task: str, seed: int) -> tuple[str, str]:
        if (task, seed) not in self._hashes:
            scene = self.scene(task, seed)
            self._hashes[(task, seed)] = scene.obstacle_hash(), setup_hash(scene)
        return self._hashes[(task, seed)]

    def __call__(self, task: str, seed: int) -> str:
        return self._both(task, seed)[0]

    def setup(self, task: str, seed: int) -> str:
        return self._both(task, seed)[1]


def stale_records(records: list[dict], tasks, hashes: SceneHashes, seeds=None) -> list[dict]:
    """The records of ``tasks`` planned on scenes other than those ``make_scene`` builds now.

    Every record keeps its scene's ``obstacle_hash`` under "scene", and newer ones its ``setup_hash`` under "setup"
    (compared where present). The scene of every seed (of ``seeds`` where given: the table's) is built again and
    compared, since a generator that rejects and redraws can move some seeds and keep others; one mismatch makes
    all of that method's records of the task stale, since a method's trials are planned, or taken from another log,
    together. Records with no hash (logged before hashes were kept) cannot be checked and count as stale too.
    """
    checked = None if seeds is None else set(seeds)
    stale = [t for t in records if t["task"] in tasks and "scene" not in t]
    for task in tasks:
        for method in sorted({t["method"] for t in records if t["task"] == task}):
            mine = [t for t in records if t["task"] == task and t["method"] == method and "scene" in t]
            if any(t["scene"] != hashes(task, t["seed"])
                   or ("setup" in t and t["setup"] != hashes.setup(task, t["seed"]))
                   for t in mine if checked is None or t["seed"] in checked):
                stale += mine
    return stale


def settings_record(*settings) -> dict:
    """Every field of these settings dataclasses, as JSON gives it back: a log's ``options``, so that a changed
    default is a change of settings too, not only a changed ``--set``."""
    return json.loads(json.dumps({type(x).__name__: asdict(x) for x in settings}))


def differing(theirs: dict, mine: dict) -> list[str]:
    """The settings in which two logs' configs differ; ``options`` only where both record them (logs written
    before the key hold only the changed fields, ``set``). A difference in ``options`` is named by its fields."""
    keys = set(theirs) | set(mine)
    if "options" not in theirs or "options" not in mine:
        keys.discard("options")
    out = sorted(k for k in keys - {"options"} if theirs.get(k) != mine.get(k))
    if "options" in keys:
        a, b = theirs["options"], mine["options"]
        out += [f"{kind}.{field}" for kind in sorted(set(a) | set(b))
                for field in sorted(set(a.get(kind, {})) | set(b.get(kind, {})))
                if a.get(kind, {}).get(field) != b.get(kind, {}).get(field)]
    return out
