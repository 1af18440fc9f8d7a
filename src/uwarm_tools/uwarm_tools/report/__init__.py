"""The tracking report of recorded runs, from the bags alone, one job a module:

- ``runs``: a bag's topics as arrays, matched by stamp (``load_run``, ``Run``); ``columns``: one topic's
  messages as columns (decoded, deduplicated by stamp), and ``ReportError``;
- ``metrics``: the per-joint metrics; ``tables``: Table 4 and the metric tables (Markdown, CSV);
- ``figures``: the plots; ``engagement``: an engaged run's hold, arming and tracking from Eq. 17's start;
- ``timeline``: a run's events; ``judged``: the part of a run judged (a wall-clock run's armed, started
  part from the scenario's t = 0) and whether the run is whole;
- ``document``: the report's files (report.md, report.json, tables, figures; written atomically);
- ``cli``: ``uwarm report`` (``python -m uwarm_tools.report``).

The names below are the package's API.
"""

from .cli import main
from .columns import ReportError
from .document import compute_report, cut_short, report_markdown, write_report
from .runs import Run, load_run

__all__ = ["ReportError", "Run", "compute_report", "cut_short", "load_run", "main", "report_markdown", "write_report"]
