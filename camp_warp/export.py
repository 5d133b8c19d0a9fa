"""Trajectory files: time-stamped joint positions as ``.npz``, ``.csv`` or ``.json``, written and read back exactly.

Every format holds the joint names, a time stamp per waypoint and the (T, n) float64 positions, how the time stamps
were chosen (``timing``: "planned", "default", "given" or "fastest", see ``save_trajectory``), and, when the
trajectory was planned for a scene, the scene's task, seed and hash (``scene_hash``: its obstacles, start, goal and
robot limits, which tell an edited copy of a task's scene from the scene itself). Text formats write each float as
its shortest exact decimal (Python's ``repr``), so all three formats reload bit for bit.

- ``.npz``: arrays ``joint_names`` (n,) str, ``time`` (T,), ``positions`` (T, n), and 0-d ``timing``, ``task``,
  ``seed``, ``scene_hash`` when known.
- ``.csv``: optional comment lines ``# task: NAME``, ``# seed: N``, ``# scene_hash: HEX`` and ``# timing: planned``,
  then a header row ``time,<joint names...>`` and one row per waypoint.
- ``.json``: an object with keys ``joint_names``, ``time``, ``positions`` (a list of rows), and optional ``timing``,
  ``task``, ``seed``, ``scene_hash``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import struct
import uuid
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Callable

import mujoco
import numpy as np

from camp_warp import checks
from camp_warp.errors import InputError, JointNameError
from camp_warp.types import Robot, Scene

FORMATS = (".npz", ".csv", ".json")
# How a file's time stamps were chosen: over the duration a PlanResult was planned and checked for (its duration,
# else PlanOptions' default), over PlanOptions' default duration for a bare array (nothing says how it was planned),
# over a duration the caller gave, or the shortest uniform timing within the velocity limits.
TIMINGS = ("planned", "default", "given", "fastest")
_SEED_LIMIT = 2 ** 63   # seeds are recorded as 64-bit integers (an .npz file's int64): 0 <= seed < 2**63
_KEYS = ("joint_names", "time", "positions", "timing", "task", "seed", "scene_hash")   # of .json and .npz files

# The shortest timing is stretched by this factor so that, after the time stamps are rounded to float64, no
# step's speed lands a rounding error above its limit.
_TIMING_SLACK = 1.0 + 1e-9


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A time-stamped joint trajectory, as written by ``save_trajectory`` and read by ``load_trajectory``."""

    joint_names: tuple[str, ...]
    time: np.ndarray        # (T,) [s] strictly increasing, from 0 for trajectories this module times
    positions: np.ndarray   # (T, n) float64 [rad or m], columns in the order of ``joint_names``
    task: str | None = None
    seed: int | None = None
    scene_hash: str | None = None   # sha256 hex of the scene it was planned for (``scene_hash``)
    timing: str | None = None       # one of TIMINGS; None for a file that does not say

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    def __repr__(self) -> str:
        where = f", task={self.task!r}, seed={self.seed}" if self.task is not None else ""
        timing = f" ({self.timing})" if self.timing else ""
        return (f"Trajectory({self.positions.shape[0]} waypoints x {len(self.joint_names)} joints, "
                f"{self.duration:.3f} s{timing}{where})")


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise InputError(f"{path}: unknown trajectory format {path.suffix or '(no suffix)'!r}; "
                         f"use one of {', '.join(FORMATS)}")
    return suffix


def write_atomically(path, write: Callable[[IO], None], binary: bool = False) -> None:
    """Writes a file through ``write(f)`` into a new file beside ``path``, then renames it over ``path``: an
    existing file is replaced whole or not at all (a full disk or an exception in ``write`` leaves it as it was).
    Missing folders are made. An OSError (no permission, a folder at ``path``, a full disk) becomes an InputError
    that names the path."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            with open(tmp, "xb") if binary else open(tmp, "x", encoding="utf-8", newline="") as f:
                write(f)
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
    except OSError as e:
        raise InputError(f"{path}: could not write the file: {e.strerror or e}") from e


def _units(robot: Robot) -> list[str]:
    slide = robot.model.jnt_type[robot.joint_ids] == mujoco.mjtJoint.mjJNT_SLIDE
    return ["m/s" if s else "rad/s" for s in slide]


def scene_hash(scene: Scene) -> str:
    """sha256 (hex) of what a trajectory's check depends on besides the trajectory: the obstacles (type, name, pose,
    size, mesh), the start and the goal, and the robot's joint names, joint limits and velocity limits, rounded to
    1e-9 (and -0 read as 0, so that a value retyped by hand hashes as it was). Trajectory files record it, so that
    a file planned on an edited copy of a task's scene is told from one planned on the scene itself."""
    import hashlib

    def numbers(a) -> bytes:
        return (np.round(np.asarray(a, np.float64), 9) + 0.0).tobytes()

    h = hashlib.sha256()
    for o in scene.obstacles:
        h.update(f"{o.type}|{o.name}|".encode() + numbers(o.pos) + numbers(o.quat) + numbers(o.size))
        if o.vertices is not None:
            h.update(numbers(o.vertices) + np.asarray(o.faces, np.int64).tobytes())
    robot = scene.robot
    h.update("|".join(robot.joint_names).encode())
    for a in (scene.q_start, scene.q_goal, robot.lower, robot.upper, robot.velocity_limit):
        h.update(numbers(a))
    return h.hexdigest()


def _robot(name: str, robot) -> Robot:
    if not isinstance(robot, Robot):
        raise InputError(f"{name} must be a Robot (from load_robot()); got {type(robot).__name__} {robot!r}")
    return robot


def _real(where: str, value) -> np.ndarray:
    """``value`` as a float64 array; a complex one is refused (NumPy would drop its imaginary part with only a
    warning). Raises TypeError or ValueError where it is no numeric array at all."""
    a = np.asarray(value)
    if np.iscomplexobj(a):
        raise InputError(f"{where} must hold real numbers; got complex values (dtype {a.dtype})")
    return np.array(a, dtype=np.float64)


def trajectory_positions(robot: Robot, trajectory) -> np.ndarray:
    """The (T >= 2, n) float64 positions of ``trajectory`` for ``robot``, checked: finite, numeric, the robot's width."""
    try:
        q = _real("a trajectory", trajectory)
    except InputError:
        raise
    except (TypeError, ValueError) as e:
        raise InputError(f"a trajectory must be a numeric array (T, {robot.n}): {e}") from e
    if q.ndim != 2 or q.shape[0] < 2 or q.shape[1] != robot.n:
        raise InputError(f"a trajectory has shape (T >= 2, {robot.n}) for this robot's {robot.n} joints; "
                         f"got {q.shape}")
    if not np.all(np.isfinite(q)):
        row, col = np.argwhere(~np.isfinite(q))[0]
        raise InputError(f"the trajectory holds a non-finite value (first at waypoint {row}, joint "
                         f"{robot.joint_names[col]!r})")
    return q


def _time_stamps(robot: Robot, q: np.ndarray, duration) -> np.ndarray:
    """Uniform time stamps (T,) over ``duration`` seconds, or the shortest that keep every joint within its velocity
    limit for ``duration="fastest"``."""
    limit = np.asarray(robot.velocity_limit, dtype=np.float64)
    if np.any(~(limit > 0)):
        k = int(np.flatnonzero(~(limit > 0))[0])
        raise InputError(f"joint {robot.joint_names[k]!r} has velocity limit {limit[k]}; limits must be > 0")
    step = np.abs(np.diff(q, axis=0)).max(axis=0)   # (n,) largest change of each joint between waypoints
    segments = q.shape[0] - 1
    shortest = float(np.max(step / limit)) * segments * _TIMING_SLACK
    if isinstance(duration, str):
        if shortest == 0.0:
            raise InputError("the trajectory does not move, so it has no fastest timing; give a duration")
        return np.linspace(0.0, shortest, q.shape[0])
    time = np.linspace(0.0, duration, q.shape[0])
    speed = step / np.diff(time).min()   # (n,) peak speed of each joint
    over = speed / limit
    if np.any(over > _TIMING_SLACK):
        k = int(np.argmax(over))
        unit = _units(robot)[k]
        others = int(np.sum(over > _TIMING_SLACK)) - 1
        raise InputError(
            f"duration {duration:g} s is too short: joint {robot.joint_names[k]!r} would move at "
            f"{speed[k]:.4g} {unit}, {speed[k] - limit[k]:.4g} {unit} over its limit of {limit[k]:.4g} {unit} "
            f"({over[k]:.3g} times the limit)" + (f"; {others} more joints exceed theirs" if others else "")
            + f"; the shortest duration within every limit is {math.ceil(shortest * 1000) / 1000!r} s")
    return time


def _timing(trajectory, duration) -> tuple[object, float | str, str]:
    """The positions, the duration (seconds or "fastest") and the ``timing`` a file records, from
    ``save_trajectory``'s arguments."""
    from camp_warp.types import PlanOptions, PlanResult

    positions = trajectory
    planned, timing = PlanOptions.duration, "default"   # a bare array: nothing says how it was planned
    if isinstance(trajectory, PlanResult):
        if trajectory.trajectory is None:
            raise InputError(f"the plan failed ({trajectory.failure}): it has no trajectory to save")
        positions = trajectory.trajectory
        planned = trajectory.duration if trajectory.duration is not None else planned
        timing = "planned"
    if duration is None:
        return positions, planned, timing
    if isinstance(duration, str):
        if duration != "fastest":
            raise InputError(f"duration takes a number of seconds, \"fastest\" or None (the planned or default "
                             f"duration); got {duration!r}")
        return positions, duration, "fastest"
    if isinstance(duration, bool) or not isinstance(duration, (int, float, np.floating, np.integer)) or \
            not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be a finite number of seconds > 0, \"fastest\" or None; got {duration!r}")
    return positions, float(duration), "given"


def save_trajectory(path, trajectory, robot: Robot, duration: float | str | None = None,
                    scene: Scene | None = None) -> Trajectory:
    """Writes a joint trajectory with time stamps to ``path``; the suffix picks the format.

    Args:
        path: destination ending in ``.npz``, ``.csv`` or ``.json``.
        trajectory: joint positions (T, n) in the order of ``robot.joint_names``, e.g. ``PlanResult.trajectory``,
            or the ``PlanResult`` itself (its trajectory, over the duration it was planned and checked for).
        robot: the robot the trajectory is for (joint names and velocity limits).
        duration: how the waypoints are timed, uniformly spaced. None (the default): a ``PlanResult`` over the
            duration it was planned for (its own, else ``PlanOptions.duration``'s default), recorded as
            ``timing="planned"``; a bare array, which does not say how it was planned, over ``PlanOptions.duration``'s
            default (10 s), recorded as ``timing="default"``. A number of seconds: over that (``timing="given"``).
            ``"fastest"``: the shortest uniform timing within ``robot.velocity_limit``, set by the largest per-step
            change of each joint, which runs some joint at its limit (``timing="fastest"``).
        scene: if given, its task, seed and hash are recorded.

    Returns:
        The ``Trajectory`` that was written.

    Raises:
        InputError: an unknown suffix, a malformed (or complex) trajectory, a ``robot`` that is not a ``Robot``, a
            scene seed past 2**63 - 1, or a ``duration`` under which a joint would exceed its velocity limit (the
            message names the joint, its speed, the excess, and the shortest duration).
    """
    path = checks.path("path", path)
    _robot("save_trajectory: robot", robot)
    suffix = _suffix(path)
    if scene is not None:
        from camp_warp.io import check_scene

        check_scene(scene)
    positions, duration, timing = _timing(trajectory, duration)
    q = trajectory_positions(robot, positions)
    out = Trajectory(
        joint_names=tuple(robot.joint_names),
        time=_time_stamps(robot, q, duration),
        positions=q,
        task=None if scene is None else str(scene.task),
        seed=None if scene is None else int(scene.seed),
        scene_hash=None if scene is None else scene_hash(scene),
        timing=timing,
    )
    if suffix == ".csv" and out.task is not None and len(out.task.splitlines()) > 1:
        raise InputError(f"{path}: the task name {out.task!r} has a line break, which a CSV comment line cannot "
                         f"hold; write .json or .npz")
    if out.seed is not None and not 0 <= out.seed < _SEED_LIMIT:
        raise InputError(f"{path}: the scene's seed {out.seed} does not fit the 64-bit integer that a trajectory "
                         f"file's seed field holds (0 <= seed < 2**63)")
    write_atomically(path, lambda f: _WRITERS[suffix](f, out), binary=suffix == ".npz")
    return out


def _write_npz(f: IO, t: Trajectory) -> None:
    arrays = {"joint_names": np.array(t.joint_names, dtype=str), "time": t.time, "positions": t.positions}
    if t.task is not None:
        arrays["task"] = np.array(t.task, dtype=str)
    if t.seed is not None:
        arrays["seed"] = np.array(t.seed, dtype=np.int64)
    if t.scene_hash is not None:
        arrays["scene_hash"] = np.array(t.scene_hash, dtype=str)
    if t.timing is not None:
        arrays["timing"] = np.array(t.timing, dtype=str)
    np.savez(f, **arrays)   # to a file object, so that NumPy appends no second suffix


def _write_csv(f: IO, t: Trajectory) -> None:
    if t.task is not None:
        f.write(f"# task: {t.task}\n")
    if t.seed is not None:
        f.write(f"# seed: {t.seed}\n")
    if t.scene_hash is not None:
        f.write(f"# scene_hash: {t.scene_hash}\n")
    if t.timing is not None:
        f.write(f"# timing: {t.timing}\n")
    w = csv.writer(f, lineterminator="\n")
    w.writerow(("time",) + t.joint_names)
    for ti, row in zip(t.time.tolist(), t.positions.tolist()):
        w.writerow([repr(ti)] + [repr(x) for x in row])


def _write_json(f: IO, t: Trajectory) -> None:
    doc = {"joint_names": list(t.joint_names), "time": t.time.tolist(), "positions": t.positions.tolist()}
    if t.task is not None:
        doc["task"] = t.task
    if t.seed is not None:
        doc["seed"] = t.seed
    if t.scene_hash is not None:
        doc["scene_hash"] = t.scene_hash
    if t.timing is not None:
        doc["timing"] = t.timing
    json.dump(doc, f, allow_nan=False)   # json writes floats with repr: exact round trip
    f.write("\n")


_WRITERS = {".npz": _write_npz, ".csv": _write_csv, ".json": _write_json}


def load_trajectory(path, robot: Robot | None = None) -> Trajectory:
    """Reads a trajectory written by ``save_trajectory`` (or by hand in the same layout).

    Args:
        path: a ``.npz``, ``.csv`` or ``.json`` file.
        robot: if given, the columns are reordered into ``robot.joint_names``.

    Returns:
        A ``Trajectory`` with float64 ``time`` (T,) and ``positions`` (T, n).

    Raises:
        InputError: an unknown suffix, a missing file, or a malformed one (missing keys or columns, ragged rows,
            non-numeric, complex or non-finite values, time stamps that do not increase, a seed outside
            0 <= seed < 2**63, nesting too deep to read); the message names the file. A ``robot`` that is not a
            ``Robot``.
        JointNameError: with ``robot``, a joint in the file that the robot lacks, or a robot joint the file lacks.
    """
    path = checks.path("path", path)
    if robot is not None:
        _robot("load_trajectory: robot", robot)
    suffix = _suffix(path)
    if not path.is_file():
        raise InputError(f"{path}: no such trajectory file")
    names, time, positions, task, seed, scene, timing = {".npz": _read_npz, ".csv": _read_csv,
                                                         ".json": _read_json}[suffix](path)
    t = checked_trajectory(path, names, time, positions, task, seed, scene, timing)
    return t if robot is None else in_robot_order(t, robot, str(path))


# What zipfile and NumPy raise on a damaged archive or array header: a bad header, an unknown compression method
# or an "encrypted" flag (RuntimeError), a corrupt deflate stream, a header that is not a Python literal, a member
# named in the directory but missing.
_BROKEN_NPZ = (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError, RuntimeError, zlib.error,
               struct.error, SyntaxError, KeyError, OverflowError)


def _read_npz(path: Path):
    try:
        with open(path, "rb") as f:   # our file object: NumPy leaves its own open when a damaged archive raises
            if not f.read(6).startswith((b"PK", b"\x93NUMPY")):   # NumPy reads anything else as a pickle
                raise ValueError("it is neither a zip archive (an .npz file) nor a NumPy array file")
            f.seek(0)
            z = np.load(f, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):   # an .npy array (or text) under an .npz name
                raise ValueError(f"it holds a single {type(z).__name__}, not an archive of named arrays")
            with z:
                data = {k: z[k] for k in z.files}
    except _BROKEN_NPZ as e:
        raise InputError(f"{path}: not a readable .npz file of plain arrays: {e or type(e).__name__}") from e
    missing = [k for k in ("joint_names", "time", "positions") if k not in data]
    if missing:
        raise InputError(f"{path}: missing arrays {missing}; found {sorted(data)}")
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise InputError(f"{path}: unknown arrays {unknown}; a trajectory file holds {list(_KEYS)}")
    names = data["joint_names"]
    if names.dtype.kind != "U" or names.ndim != 1:
        raise InputError(f"{path}: 'joint_names' must be a 1-D string array; got dtype {names.dtype}, "
                         f"shape {names.shape}")
    for key in ("time", "positions"):
        if data[key].dtype.kind not in "fiu":
            raise InputError(f"{path}: {key!r} must be numeric; got dtype {data[key].dtype}")
    task = data.get("task")
    seed = data.get("seed")
    if task is not None and (task.dtype.kind != "U" or task.ndim != 0):
        raise InputError(f"{path}: 'task' must be a 0-d string array; got dtype {task.dtype}, shape {task.shape}")
    if seed is not None and (seed.dtype.kind not in "iu" or seed.ndim != 0):
        raise InputError(f"{path}: 'seed' must be a 0-d integer array; got dtype {seed.dtype}, shape {seed.shape}")
    text = {}
    for key in ("scene_hash", "timing"):
        a = data.get(key)
        if a is not None and (a.dtype.kind != "U" or a.ndim != 0):
            raise InputError(f"{path}: {key!r} must be a 0-d string array; got dtype {a.dtype}, shape {a.shape}")
        text[key] = None if a is None else str(a)
    return ([str(n) for n in names], data["time"], data["positions"],
            None if task is None else str(task), None if seed is None else int(seed),
            text["scene_hash"], text["timing"])


def _read_csv(path: Path):
    try:
        text = path.read_text(encoding="utf-8-sig")   # -sig: a byte-order mark, as spreadsheets write one, is dropped
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a UTF-8 text file: {e}") from e
    meta: dict[str, str] = {}
    lines = text.splitlines()
    body_start = next((i for i, line in enumerate(lines) if not line.startswith("#")), len(lines))
    for line in lines[:body_start]:   # leading comments: "# task: NAME", "# seed: N", "# scene_hash: HEX", ...
        key, sep, value = line[1:].partition(":")
        if sep and key.strip() in ("task", "seed", "scene_hash", "timing"):   # "# task: NAME": NAME as written, spaces and all
            meta[key.strip()] = value[1:] if value.startswith(" ") else value
    try:
        rows = [(body_start + i + 1, r)
                for i, r in enumerate(csv.reader(io.StringIO("\n".join(lines[body_start:])))) if r]
    except csv.Error as e:   # a field over csv.field_size_limit() characters, a stray quote in strict mode
        raise InputError(f"{path}: not readable as CSV: {e}") from None
    if not rows:
        raise InputError(f"{path}: no header row; expected 'time,<joint names...>'")
    header_line, header = rows[0]
    if header[0].strip() != "time" or len(header) < 2:
        raise InputError(f"{path}: line {header_line}: the header must be 'time,<joint names...>'; "
                         f"got {','.join(header)!r}")
    names = [h.strip() for h in header[1:]]
    values = []
    for line_no, r in rows[1:]:
        if len(r) != len(header):
            raise InputError(f"{path}: line {line_no} has {len(r)} columns; the header has {len(header)}")
        try:
            values.append([float(x) for x in r])
        except ValueError:
            col = next(c for c, x in enumerate(r) if not _is_float(x))
            raise InputError(f"{path}: line {line_no}, column {header[col]!r}: {r[col]!r} is not a number") from None
    if not values:
        raise InputError(f"{path}: a header but no waypoint rows")
    a = np.array(values, dtype=np.float64)
    seed = meta.get("seed")
    if seed is not None:
        try:
            seed = int(seed)
        except ValueError:
            raise InputError(f"{path}: '# seed:' must be an integer; got {seed!r}") from None
    return names, a[:, 0], a[:, 1:], meta.get("task"), seed, meta.get("scene_hash"), meta.get("timing")


def _is_float(x: str) -> bool:
    try:
        float(x)
    except ValueError:
        return False
    return True


def _read_json(path: Path):
    try:
        # NaN and Infinity read as floats, so that the check of their field names it
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise InputError(f"{path}: not valid JSON: {e}") from e
    except RecursionError:   # "[[[[..." nested deeper than Python's parser recurses
        raise InputError(f"{path}: not a trajectory file: its JSON is nested too deeply to read (a trajectory "
                         f"file holds lists of numbers, two deep)") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: the top level must be an object with keys joint_names, time, positions; "
                         f"got {type(doc).__name__}")
    missing = [k for k in ("joint_names", "time", "positions") if k not in doc]
    if missing:
        raise InputError(f"{path}: missing keys {missing}; found {sorted(doc)}")
    unknown = sorted(set(doc) - set(_KEYS))
    if unknown:
        raise InputError(f"{path}: unknown keys {unknown}; a trajectory file holds {list(_KEYS)}")
    names = doc["joint_names"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InputError(f"{path}: 'joint_names' must be a list of strings")
    time = doc["time"]
    if not isinstance(time, list) or not all(_is_number(x) for x in time):
        raise InputError(f"{path}: 'time' must be a list of numbers")
    positions = doc["positions"]
    if not isinstance(positions, list) or not all(isinstance(r, list) for r in positions):
        raise InputError(f"{path}: 'positions' must be a list of rows (lists of numbers)")
    for i, r in enumerate(positions):
        if len(r) != len(names):
            raise InputError(f"{path}: positions row {i} has {len(r)} values; there are {len(names)} joint names")
        if not all(_is_number(x) for x in r):
            raise InputError(f"{path}: positions row {i} holds a value that is not a number")
    task, seed = doc.get("task"), doc.get("seed")
    if task is not None and not isinstance(task, str):
        raise InputError(f"{path}: 'task' must be a string; got {task!r}")
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise InputError(f"{path}: 'seed' must be an integer; got {seed!r}")
    scene, timing = doc.get("scene_hash"), doc.get("timing")
    for key, value in (("scene_hash", scene), ("timing", timing)):
        if value is not None and not isinstance(value, str):
            raise InputError(f"{path}: {key!r} must be a string; got {value!r}")
    try:
        time = np.array(time, dtype=np.float64)
        positions = np.array(positions, dtype=np.float64).reshape(len(positions), len(names))
    except OverflowError:
        raise InputError(f"{path}: a time stamp or position is an integer too large for a float") from None
    return names, time, positions, task, seed, scene, timing


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def checked_trajectory(path, names, time, positions, task=None, seed=None, scene=None, timing=None) -> Trajectory:
    """A ``Trajectory`` of these fields after the checks every file format shares (names, shapes, finiteness,
    strictly increasing time, real numbers, a seed 0 <= seed < 2**63, the scene hash's form, the timing's name);
    ``path`` names the source in the messages."""
    names = tuple(names)
    if not names or any(not n for n in names):
        raise InputError(f"{path}: joint_names must be non-empty; got {list(names)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{path}: joint_names repeat: {dup}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                             or not 0 <= seed < _SEED_LIMIT):
        raise InputError(f"{path}: seed must be an integer with 0 <= seed < 2**63 (a scene's seed, as a 64-bit "
                         f"integer); got {seed!r}")
    seed = None if seed is None else int(seed)
    try:
        time = _real(f"{path}: time", time)
        positions = _real(f"{path}: positions", positions)
    except InputError:
        raise
    except (TypeError, ValueError) as e:
        raise InputError(f"{path}: time and positions must be numeric arrays: {e}") from e
    if time.ndim != 1 or time.shape[0] < 2:
        raise InputError(f"{path}: a trajectory has at least two waypoints, so time must have shape (T >= 2,); got "
                         f"{time.shape}")
    if positions.shape != (time.shape[0], len(names)):
        raise InputError(f"{path}: positions have shape {positions.shape}; expected ({time.shape[0]}, "
                         f"{len(names)}) for {time.shape[0]} time stamps and {len(names)} joints")
    if not np.all(np.isfinite(time)):
        k = int(np.flatnonzero(~np.isfinite(time))[0])
        raise InputError(f"{path}: time holds a non-finite value at waypoint {k}")
    if not np.all(np.isfinite(positions)):
        row, col = np.argwhere(~np.isfinite(positions))[0]
        raise InputError(f"{path}: positions hold a non-finite value at waypoint {row}, joint {names[col]!r}")
    if np.any(np.diff(time) <= 0):
        k = int(np.flatnonzero(np.diff(time) <= 0)[0])
        raise InputError(f"{path}: time must increase; waypoint {k + 1} has time {float(time[k + 1])!r} after "
                         f"{float(time[k])!r}")
    if scene is not None:
        scene = scene.strip().lower()
        if len(scene) != 64 or any(c not in "0123456789abcdef" for c in scene):
            raise InputError(f"{path}: scene_hash must be 64 hex digits (sha256); got {scene!r}")
    if timing is not None and timing not in TIMINGS:
        raise InputError(f"{path}: timing must be one of {TIMINGS}; got {timing!r}")
    return Trajectory(names, time, positions, task, seed, scene, timing)


def in_robot_order(t: Trajectory, robot: Robot, where: str = "the trajectory") -> Trajectory:
    """``t`` with its columns in ``robot.joint_names`` order; a JointNameError names joints either side lacks."""
    unknown = [n for n in t.joint_names if n not in robot.joint_names]
    missing = [n for n in robot.joint_names if n not in t.joint_names]
    if unknown or missing:
        parts = []
        if unknown:
            parts.append(f"joints the robot does not have: {unknown}")
        if missing:
            parts.append(f"robot joints the file lacks: {missing}")
        raise JointNameError(f"{where}: its joint_names do not match the robot's: {'; '.join(parts)}. The robot's "
                             f"joints are {list(robot.joint_names)}")
    order = [t.joint_names.index(n) for n in robot.joint_names]
    return Trajectory(tuple(robot.joint_names), t.time, t.positions[:, order], t.task, t.seed, t.scene_hash,
                      t.timing)
