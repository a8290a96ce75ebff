"""Clinical statistics of instrument-tip positions (seed 001, Appendix A / Table I) and the
parameter advice derived from them (Appendix G).

- :mod:`~scopepilot.clinical.table1`: Table-I-like tables; seed 001's Table I ships as data
- :mod:`~scopepilot.clinical.appendix_g`: :func:`recommend_parameters` (r, R, K, V_max)
- :mod:`~scopepilot.clinical.statistics`: percentiles and mean per class and per case
- :mod:`~scopepilot.clinical.sources`: EndoVis'15 JSON, YOLO labels, track CSV, video
- :mod:`~scopepilot.clinical.engine`: local process pool or Ray, per-video cache
- :mod:`~scopepilot.clinical.figures`: heat map and distance histogram per case
- :mod:`~scopepilot.clinical.pipeline`: :func:`run_stats`, what ``scopepilot stats`` runs
"""

from scopepilot.clinical.appendix_g import ParameterAdvice, recommend_parameters
from scopepilot.clinical.table1 import StatsTable, TableError, TableRow, load_table, seed_table

__all__ = ["ParameterAdvice", "StatsTable", "TableError", "TableRow", "load_table",
           "recommend_parameters", "seed_table"]
