"""What the table scripts share: their arguments, the resumable trial log, the run loop, markdown and bar plots.

A table script names its tasks, its methods and the paper's numbers, then calls ``main``. Every (task, method,
scene seed) trial goes through ``camp_warp.plan_batch`` and is logged as one JSON record; the log is rewritten
atomically after every batch, so an interrupted run resumes where it stopped when started again with the same
settings.

The modules, each importing only those above it:

- ``methods``: the tables' rows and task names (``Method``, ``METHODS``, ``HOST_ONLY``, ``TASK_LABELS``);
- ``args``: the command line and the settings read from it or a log (``parser``, ``logged_config``,
  ``method_batch_sizes``, ``batch_size``, ``device_label``, ``RESULTS``);
- ``hashes``: provenance (``code_hash``, ``setup_hash``, ``scenes_digest``, ``SceneHashes``, ``stale_records``,
  ``settings_record``, ``differing``);
- ``log``: the trial log and the record of a trial (``TrialLog``, ``trial_record``);
- ``report``: summaries, markdown, notes and the bar plot (``Cell``, ``summarise``, ``markdown``,
  ``provenance_notes``, ``bar_plot``, ...);
- ``runner``: the run loop and a table script's ``main``.

Every name is re-exported here: scripts ``import tables`` (their folder, ``benchmarks/``, is on ``sys.path``) and
use ``tables.NAME``.
"""

from .methods import HOST_ONLY, METHODS, TASK_LABELS, Method
from .args import RESULTS, batch_size, device_label, logged_config, method_batch_sizes, parser
from .hashes import (CODE_FILES, PACKAGES, SceneHashes, code_hash, differing, scenes_digest, settings_record,
                     setup_hash, stale_records)
from .log import TrialLog, trial_record
from .report import (SIMPLIFICATION, Cell, bar_plot, cut_before_candidates, markdown, provenance_notes,
                     simplification_timed, summarise)
from .runner import main, run

__all__ = [
    "HOST_ONLY", "METHODS", "TASK_LABELS", "Method",
    "RESULTS", "batch_size", "device_label", "logged_config", "method_batch_sizes", "parser",
    "CODE_FILES", "PACKAGES", "SceneHashes", "code_hash", "differing", "scenes_digest", "settings_record",
    "setup_hash", "stale_records",
    "TrialLog", "trial_record",
    "SIMPLIFICATION", "Cell", "bar_plot", "cut_before_candidates", "markdown", "provenance_notes",
    "simplification_timed", "summarise",
    "main", "run",
]
