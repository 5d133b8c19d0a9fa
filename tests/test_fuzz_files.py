"""Fuzzing of scene files and trajectory files: truncated, overwritten, renamed, swapped, NaN, huge, mistyped and
deeply nested contents, and CSV fields too long to read. Every case ends in a CampError whose message names the file
(and, where one field was changed, that field), or loads and gets a verdict (a Scene checked by ``validate``, a
ValidationReport) — never another exception.

Seeded, and bounded in time: each test stops drawing cases once its budget is spent (a slow machine checks fewer).
"""

import json
import math
import os
import time

import numpy as np
import pytest

import camp_warp as cw
from conftest import cached_scene

CASES = int(os.environ.get("CAMP_WARP_FUZZ_CASES", 160))     # drawn per test (fewer once the budget is spent)
BUDGET = float(os.environ.get("CAMP_WARP_FUZZ_BUDGET", 45))  # [s] per test
SEED = int(os.environ.get("CAMP_WARP_FUZZ_SEED", 0))         # another seed draws other cases
HUGE = (1e308, -1e308, 1e400, 10 ** 30, 2 ** 64)   # 1e400 reads as inf in JSON and as a float overflow elsewhere
WRONG = ("x", None, True, [], {}, [[1]])


def _scene():
    return cached_scene("wall_traversal", 0)


def _trajectory(scene, n=12):
    return np.linspace(scene.q_start, scene.q_goal, n)


# Mutations of bytes, for every format.
def _truncate(rng, data: bytes) -> bytes:
    return data[: int(rng.integers(0, len(data)))]


def _overwrite(rng, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 8))):
        b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
    return bytes(b)


def _insert(rng, data: bytes) -> bytes:
    at = int(rng.integers(0, len(data)))
    return data[:at] + rng.bytes(int(rng.integers(1, 16))) + data[at:]


BYTE_MUTATIONS = (_truncate, _overwrite, _insert)


# Mutations of a parsed document (nested dicts and lists); each returns the new document and the names the message
# must show (any one of them), or None where the change may leave a valid file.
def _leaves(doc, path=()):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(doc, list) and doc:
        for i, v in enumerate(doc):
            yield from _leaves(v, path + (i,))
    else:
        yield path


def _keys(doc, path=()):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield path + (k,)
            yield from _keys(v, path + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _keys(v, path + (i,))


def _get(doc, path):
    for p in path:
        doc = doc[p]
    return doc


def _field(path) -> str:
    """The innermost key of a path: the name a message about it gives."""
    return next(str(p) for p in reversed(path) if isinstance(p, str))


def _copy(doc):
    return json.loads(json.dumps(doc))


def _set_leaf(rng, doc, values):
    doc = _copy(doc)
    paths = [p for p in _leaves(doc) if p]
    path = paths[int(rng.integers(0, len(paths)))]
    value = values[int(rng.integers(0, len(values)))]
    _get(doc, path[:-1])[path[-1]] = value
    return doc, path


def _rename_key(rng, doc):
    doc = _copy(doc)
    paths = list(_keys(doc))
    path = paths[int(rng.integers(0, len(paths)))]
    parent = _get(doc, path[:-1])
    new = path[-1] + "_x"
    parent[new] = parent.pop(path[-1])
    return doc, path, new


def _swap_values(rng, doc):
    """Two values of one table exchanged (start and goal, pos and size, ...)."""
    doc = _copy(doc)
    tables = [p for p in _keys(doc) if isinstance(_get(doc, p), dict) and len(_get(doc, p)) >= 2] + [()]
    path = tables[int(rng.integers(0, len(tables)))]
    table = _get(doc, path)
    a, b = rng.choice(list(table), 2, replace=False)
    table[a], table[b] = table[b], table[a]
    return doc, path + (str(a),), str(b)


def _mutate_doc(rng, doc):
    """A mutated document, the field it changed and the names a refusal must give (any one)."""
    kind = int(rng.integers(0, 5))
    if kind == 0:
        doc, path = _set_leaf(rng, doc, (math.nan,))
        return doc, "nan", {_field(path)}
    if kind == 1:
        doc, path = _set_leaf(rng, doc, HUGE)
        return doc, "huge", {_field(path)}
    if kind == 2:
        doc, path = _set_leaf(rng, doc, WRONG)
        return doc, "wrong type", {_field(path)}
    if kind == 3:
        doc, path, new = _rename_key(rng, doc)
        return doc, "renamed", {_field(path), new}
    doc, path, other = _swap_values(rng, doc)
    return doc, "swapped", {_field(path), other}


# Mutations of a document's text: each takes the generator and the document and returns the file's bytes, written by
# ``text(doc)`` (the format's writer); a refusal must name the file.
_SENTINEL = "__camp_warp_fuzz__"


def _with_value(rng, doc, text, value: str) -> bytes:
    """The document's text with one leaf replaced by ``value``, written as is."""
    doc, _ = _set_leaf(rng, doc, (_SENTINEL,))
    written = text(doc)
    quoted = json.dumps(_SENTINEL)
    return (written.replace(quoted, value, 1) if quoted in written else written.replace(_SENTINEL, value, 1)).encode()


def _deep(text):
    """One value nested thousands of lists deep (a parser that recurses per level runs out of stack), or a few
    dozen (which parses, and is then no number)."""
    def deep_nesting(rng, doc):
        depth = int(rng.choice([50, 2000, 100000]))
        return _with_value(rng, doc, text, "[" * depth + "1" + "]" * depth)
    return deep_nesting


def _long_field(text):
    """One value longer than the csv module reads in a field (131072 characters)."""
    def long_field(rng, doc):
        return _with_value(rng, doc, text, "1" * int(rng.integers(131073, 300000)))
    return long_field


def _check(message: str, file, names=None):
    assert str(file) in message, message
    if names is not None:
        assert any(n in message for n in names), (names, message)


def _budget(rng_seed):
    rng = np.random.default_rng(rng_seed + [SEED])
    t0 = time.perf_counter()
    for case in range(CASES):
        if time.perf_counter() - t0 > BUDGET:
            break
        yield case, rng


# Scene files.
def _toml(doc) -> str:
    """A small TOML writer for scene documents (top-level values, tables, and the [[obstacles]] array)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
        if isinstance(v, (int, str)):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + "}"
        return '"none"'   # TOML has no null: a string, which is just as wrong

    lines = [f"{json.dumps(k)} = {value(v)}" for k, v in doc.items()
             if not isinstance(v, dict) and not (k == "obstacles" and isinstance(v, list)
                                                 and v and all(isinstance(o, dict) for o in v))]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{json.dumps(k)}]")
            lines += [f"{json.dumps(a)} = {value(b)}" for a, b in v.items()]
        elif k == "obstacles" and isinstance(v, list) and v and all(isinstance(o, dict) for o in v):
            for o in v:
                lines.append("[[obstacles]]")
                lines += [f"{json.dumps(a)} = {value(b)}" for a, b in o.items()]
    return "\n".join(lines) + "\n"


def _load_scene_or_refuse(path, robot, names=None):
    try:
        scene = cw.load_scene(path, robot=robot)
    except cw.CampError as e:
        _check(str(e), path, names)
        return "refused"
    report = cw.validate(scene, np.stack([scene.q_start, scene.q_goal]), device="cpu")
    assert isinstance(report, cw.ValidationReport)
    return "verdict"


def _run_cases(tmp_path, suffix, seed, base: bytes, doc, write, names_kept, outcome,
               text_mutations=()) -> dict[str, int]:
    """Draws the cases: 40 % the file's bytes damaged, 15 % (where there are ``text_mutations``) its text changed,
    the rest its document changed and written by ``write(path, doc)`` (``names_kept(kind)``: whether a refusal must
    name the changed field). ``outcome(path, names, rng)`` loads each; returns how many of each kind were refused
    and how many got a verdict."""
    seen: dict[str, int] = {}
    for case, rng in _budget(seed):
        path = tmp_path / f"case{case}{suffix}"
        draw = rng.random()
        if draw < 0.4:
            mutation = BYTE_MUTATIONS[int(rng.integers(0, len(BYTE_MUTATIONS)))]
            path.write_bytes(mutation(rng, base))
            kind, names = mutation.__name__, None
        elif text_mutations and draw < 0.55:
            mutation = text_mutations[int(rng.integers(0, len(text_mutations)))]
            path.write_bytes(mutation(rng, doc))
            kind, names = mutation.__name__, None
        else:
            mutated, kind, names = _mutate_doc(rng, doc)
            names = names if names_kept(kind) else None
            write(path, mutated)
        key = f"{kind}: {outcome(path, names, rng)}"
        seen[key] = seen.get(key, 0) + 1
    # The budget may stop a slow machine after a few cases: the share refused, not a count, is what is checked.
    drawn = sum(seen.values())
    refused = sum(v for k, v in seen.items() if k.endswith("refused"))
    assert drawn >= 1 and 10 * refused >= drawn, seen
    return seen


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_fuzzed_scene_files_are_refused_by_name_or_get_a_verdict(tmp_path, suffix):
    scene = _scene()
    cw.save_scene(scene, tmp_path / "base.json")
    doc = json.loads((tmp_path / "base.json").read_text())
    doc["robot"] = {k: v for k, v in doc["robot"].items() if k != "velocity_limit"}   # keeps the cases quick
    text = (lambda d: json.dumps(d, allow_nan=True)) if suffix == ".json" else _toml
    # Half the cases read the file's own robot ([robot] names the default robot's joints).
    print(_run_cases(tmp_path, suffix, [7, len(suffix)], text(doc).encode(), doc,
                     lambda path, d: path.write_text(text(d)), lambda kind: True,
                     lambda path, names, rng: _load_scene_or_refuse(path, scene.robot if rng.random() < 0.5 else None,
                                                                    names),
                     (_deep(text),)))


# Trajectory files.
def _trajectory_doc(t: cw.Trajectory) -> dict:
    doc = {"joint_names": list(t.joint_names), "time": t.time.tolist(), "positions": t.positions.tolist(),
           "timing": t.timing, "task": t.task, "seed": t.seed, "scene_hash": t.scene_hash}
    return doc


def _csv(doc) -> str:
    lines = [f"# {k}: {doc[k]}" for k in ("timing", "task", "seed", "scene_hash") if k in doc]
    def listed(v):
        return v if isinstance(v, list) else [v]

    names, time_, rows = (listed(doc.get(k, [])) for k in ("joint_names", "time", "positions"))
    lines.append(",".join(["time"] + [str(n) for n in names]))
    for i, r in enumerate(rows):
        stamp = time_[i] if i < len(time_) else ""
        lines.append(",".join(str(x) for x in [stamp] + (r if isinstance(r, list) else [r])))
    return "\n".join(lines) + "\n"


def _npz(path, doc) -> None:
    arrays = {}
    for k, v in doc.items():
        try:
            arrays[k] = np.array(v)
        except (ValueError, OverflowError):
            arrays[k] = np.array(str(v))
        if arrays[k].dtype == object:
            arrays[k] = np.array(str(v))
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _load_trajectory_or_refuse(path, scene, names=None):
    try:
        t = cw.load_trajectory(path, scene.robot)
    except cw.CampError as e:
        _check(str(e), path, names)
        return "refused"
    report = cw.validate(scene, t, device="cpu")
    assert isinstance(report, cw.ValidationReport)
    return "verdict"


@pytest.mark.parametrize("suffix", [".json", ".csv", ".npz"])
def test_fuzzed_trajectory_files_are_refused_by_name_or_get_a_verdict(tmp_path, suffix):
    scene = _scene()
    t = cw.save_trajectory(tmp_path / f"base{suffix}", _trajectory(scene), scene.robot, scene=scene)
    writers = {".json": lambda path, d: path.write_text(json.dumps(d, allow_nan=True)),
               ".csv": lambda path, d: path.write_text(_csv(d)), ".npz": _npz}
    # A CSV file's columns and comments and an .npz file's arrays have no types, and their layout is not the
    # document's: only a changed value (NaN, huge), and a renamed array, must be named as the field.
    kept = {".json": ("nan", "huge", "wrong type", "renamed", "swapped"), ".csv": ("nan", "huge"),
            ".npz": ("nan", "huge", "renamed")}[suffix]
    text = {".json": (_deep(lambda d: json.dumps(d, allow_nan=True)),), ".csv": (_long_field(_csv),),
            ".npz": ()}[suffix]
    print(_run_cases(tmp_path, suffix, [11, len(suffix)], (tmp_path / f"base{suffix}").read_bytes(),
                     _trajectory_doc(t), writers[suffix], lambda kind: kind in kept,
                     lambda path, names, rng: _load_trajectory_or_refuse(path, scene, names), text))
