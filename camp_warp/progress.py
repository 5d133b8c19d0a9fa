"""Progress of a plan: the stage it is in, for how many scenes, on a tqdm bar or to a function of the caller's.

``plan``/``plan_batch(progress=...)``: None or False (the default) says nothing; True draws a tqdm bar on stderr; a
callable is called as ``progress(stage, step, steps, n_scenes)`` when each stage starts (``step`` counts from 0
to ``steps``), and once more with stage ``"done"`` and ``step == steps`` when the plan returns. A batch planned in
chunks of scenes (``PlanOptions.chunk_scenes``) runs the stages once per chunk, and ``steps`` counts them all.
"""

from __future__ import annotations

import sys
from typing import Callable

from camp_warp.errors import InputError

# CAMP's stages as a plan runs them (pipeline._Run.stage names them); the baselines and sharded plans report only
# their start ("planning") and their end.
CAMP_STAGES = ("guides", "layering", "hand_search", "arm_relaxation", "shortcut", "coarse", "ranking", "fine",
               "validation")
LABELS = {"guides": "arm guides", "layering": "layering", "hand_search": "hand search",
          "arm_relaxation": "arm relaxation", "shortcut": "hand shortcuts", "coarse": "coarse optimisation",
          "ranking": "ranking", "fine": "fine optimisation", "validation": "exact check", "planning": "planning",
          "done": "done"}


class Progress:
    """Reports the stages of one plan call to ``report(stage, step, steps, n_scenes)``."""

    def __init__(self, report: Callable[[str, int, int, int], None], n_scenes: int, stages: tuple[str, ...],
                 close: Callable[[], None] | None = None):
        self.report, self.n_scenes, self.stages, self._close = report, n_scenes, stages, close
        self.step = -1
        self.part, self.parts = 0, 1     # a plan in parts (chunks of scenes) runs the stages once per part

    def split(self, parts: int) -> None:
        """The plan runs its stages ``parts`` times (once per chunk of scenes): steps count over all parts."""
        self.parts = max(1, parts)

    def stage(self, name: str, part: int = 0) -> None:
        if name not in self.stages:      # a stage of no interest to a reader ("other")
            return
        self.part = part
        self.step = part * len(self.stages) + self.stages.index(name)
        self.report(name, self.step, self.parts * len(self.stages), self.n_scenes)

    def done(self) -> None:
        steps = self.parts * len(self.stages)
        self.report("done", steps, steps, self.n_scenes)
        if self._close is not None:
            self._close()


def _bar(n_scenes: int, stages: tuple[str, ...], what: str) -> Progress:
    from tqdm import tqdm

    bar = tqdm(total=len(stages), desc=f"{what}, {n_scenes} scene{'s' * (n_scenes != 1)}", unit="stage",
               file=sys.stderr, leave=False, dynamic_ncols=True,
               bar_format="{desc}: {n_fmt}/{total_fmt} stages |{bar}| {elapsed} {postfix}")

    def report(stage, step, steps, n):
        bar.total = steps
        bar.n = step
        bar.set_postfix_str(LABELS.get(stage, stage), refresh=True)

    return Progress(report, n_scenes, stages, bar.close)


def make(progress, n_scenes: int, method: str) -> Progress | None:
    """The ``Progress`` a plan call's ``progress=`` argument asks for (None: none)."""
    stages = CAMP_STAGES if method == "camp" else ("planning",)
    if progress is None or progress is False:
        return None
    if progress is True:
        return _bar(n_scenes, stages, {"camp": "CAMP", "sharded": "plan on several devices"}.get(method, method))
    if callable(progress):
        return Progress(progress, n_scenes, stages)
    raise InputError(f"progress takes True (a bar on stderr), False or None (quiet), or a function "
                     f"progress(stage, step, steps, n_scenes); got {type(progress).__name__} {progress!r}")


# The progress of the plan call running in this process (one at a time: plan calls do not nest).
active: Progress | None = None


def stage(name: str, part: int = 0) -> None:
    if active is not None:
        active.stage(name, part)


def split(parts: int) -> None:
    if active is not None:
        active.split(parts)
