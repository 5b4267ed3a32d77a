"""Self-contained HTML pages drawn by plotly: the page kit (:mod:`.kit`: :class:`Page`,
tables, :class:`Table` / :class:`Chart` / :class:`Section` and :func:`study_page`, used by
the flight review, ``octopid reproduce`` and the study pages), one flight as the page sees it
(:mod:`.flight`), its plotly figures (:mod:`.plots`) and the flight-review page
(:mod:`.review`).

Layer: output (imports metrics, scenario, kernel and the rest of output; plotly lazily).
"""

from .flight import (
    OPTIONAL_SERIES,
    Flight,
    flight_from_result,
    flight_from_run_dir,
    load_flight,
    read_run_dir,
    result_columns,
)
from .kit import PAGE_POINTS, Chart, Section, Table, study_page, verdict_cell
from .plots import FRAMES
from .review import flight_page

__all__ = ["PAGE_POINTS", "FRAMES", "OPTIONAL_SERIES", "Flight", "Table", "Chart", "Section",
           "flight_page", "load_flight", "flight_from_result", "flight_from_run_dir",
           "read_run_dir", "result_columns", "study_page", "verdict_cell"]
