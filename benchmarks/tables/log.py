"""The resumable trial log (``TrialLog``) and the record of one trial (``trial_record``)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import camp_warp as cw

from .args import batch_size
from .hashes import SceneHashes, differing, setup_hash, stale_records
from .methods import HOST_ONLY


class TrialLog:
    """The JSON record of every trial of a run, rewritten atomically (a temporary file, then a rename)."""

    def __init__(self, path: Path, config: dict, fresh: bool = False):
        self.path = Path(path)
        self.config = config
        self.trials: list[dict] = []
        if self.path.exists() and not fresh:
            data = json.loads(self.path.read_text())
            if diff := differing(data.get("config", {}), config):
                raise cw.InputError(f"{self.path} holds trials run with other settings (differing: {', '.join(diff)});"
                                 f" pass --fresh to discard them or --out to write elsewhere")
            if "options" not in data.get("config", {}):
                self.config = data.get("config", {})   # a log from before: its fields stay unknown
            self.trials = data["trials"]
        self._keys = {self.key(t) for t in self.trials}

    @staticmethod
    def key(t: dict) -> tuple:
        return t["task"], t["method"], t["seed"]

    def done(self, task: str, method: str, seed: int) -> bool:
        return (task, method, seed) in self._keys

    def add(self, records: list[dict]) -> None:
        self.trials.extend(records)
        self._keys.update(self.key(t) for t in records)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps({"config": self.config, "trials": self.trials}, indent=1))
        os.replace(tmp, self.path)

    def reuse(self, path: Path, wanted, hashes: SceneHashes | None = None) -> int:
        """Adds the records of another log that this run wants (``wanted``: (task, method, seed) keys it lacks),
        when that log was run with the same settings (its script aside), leaving out those planned on other
        versions of their scenes when ``hashes`` is given, and those of a method that the other log planned with
        another batch size; returns how many were added."""
        data = self._same_settings(path, "--reuse", ("script", "batch_size", "method_batch_size"))
        wanted = set(wanted) - self._keys
        records = [t for t in data["trials"] if self.key(t) in wanted]
        other = {m for m in {t["method"] for t in records}
                 if batch_size(data["config"], m) != batch_size(self.config, m)}
        if other:
            skipped = sum(t["method"] in other for t in records)
            records = [t for t in records if t["method"] not in other]
            print(f"--reuse {path}: {skipped} trials of {', '.join(sorted(other))} not taken, planned there with "
                  f"another batch size", file=sys.stderr)
        if hashes is not None:
            stale = {id(t) for t in stale_records(records, {t["task"] for t in records}, hashes)}
            records = [t for t in records if id(t) not in stale]
        if records and "options" in self.config and "options" not in data.get("config", {}):
            # That log is from before every field was recorded: its trials' other fields are unknown, and so,
            # once they are here, are this log's.
            self.config = {k: v for k, v in self.config.items() if k != "options"}
        if records:
            self.add(records)
        return len(records)

    def borrow(self, path: Path, cells, seeds, hashes: SceneHashes) -> int:
        """For a table composed of several machines' logs (``--host-rows``): adds, in memory only, the trials of
        ``cells`` ((task, method) pairs of ``HOST_ONLY`` methods that this log holds no trial of) and ``seeds`` that
        the log at ``path`` holds, when that log was run with the same settings apart from its device (and planned
        the method with the same batch size), leaving out those planned on other versions of their scenes; returns
        how many were added."""
        data = self._same_settings(path, "--host-rows", ("script", "device", "batch_size", "method_batch_size"))
        cells = {c for c in cells if c[1] in HOST_ONLY and not self.cell(*c, seeds)}
        other = {m for _, m in cells if batch_size(data["config"], m) != batch_size(self.config, m)}
        if other:                              # the table's header gives this log's batch sizes
            print(f"--host-rows {path}: {', '.join(sorted(other))} not taken, planned there with another batch size",
                  file=sys.stderr)
        cells = {c for c in cells if c[1] not in other}
        seeds = set(seeds)
        records = [t for t in data["trials"] if (t["task"], t["method"]) in cells and t["seed"] in seeds]
        stale = {id(t) for t in stale_records(records, {t["task"] for t in records}, hashes)}
        records = [t for t in records if id(t) not in stale]
        self.trials.extend(records)
        self._keys.update(self.key(t) for t in records)
        return len(records)

    def _same_settings(self, path: Path, option: str, ignored: tuple[str, ...]) -> dict:
        """The log at ``path``, when its settings equal this log's (the ``ignored`` keys aside)."""
        data = json.loads(Path(path).read_text())
        theirs, mine = dict(data.get("config", {})), dict(self.config)
        for key in ignored:
            theirs.pop(key, None)
            mine.pop(key, None)
        if diff := differing(theirs, mine):
            raise cw.InputError(f"{option} {path}: its trials were run with other settings (differing: {', '.join(diff)})")
        return data

    def drop(self, stale: list[dict]) -> None:
        """Removes these records (so that the run plans their trials again) and rewrites the log."""
        ids = {id(t) for t in stale}
        self.trials = [t for t in self.trials if id(t) not in ids]
        self._keys = {self.key(t) for t in self.trials}
        self.add([])

    def drop_stale_scenes(self, tasks, hashes: SceneHashes, seeds=None) -> int:
        """Drops the records of ``tasks`` planned on scenes other than those ``make_scene`` builds now (see
        ``stale_records``); returns how many."""
        stale = stale_records(self.trials, tasks, hashes, seeds)
        if stale:
            self.drop(stale)
        return len(stale)

    def cell(self, task: str, method: str, seeds) -> list[dict]:
        seeds = set(seeds)
        return sorted((t for t in self.trials if t["task"] == task and t["method"] == method and t["seed"] in seeds),
                      key=lambda t: t["seed"])


def trial_record(task, method, scene, result, batch_time, batch_size, card, code) -> dict:
    failure = result.failure
    return {
        "task": task, "method": method, "seed": scene.seed, "scene": scene.obstacle_hash(),
        "setup": setup_hash(scene),
        "success": bool(result.success),
        "failure": failure, "failure_stage": None if failure is None else failure.split(":")[0],
        "planning_time": float(result.planning_time), "batch_time": batch_time, "batch_size": batch_size,
        "stage_times": {k: float(v) for k, v in result.stage_times.items()},
        "counts": {k: int(v) for k, v in result.counts.items()},
        "ntl": cw.normalized_trajectory_length(result.trajectory) if result.success else None,
        "card": card, "code": code,
    }
