"""Sweeps and tuning over recordings: configurations × recordings replayed on a local process pool or a Dask cluster,
journaled for resume, aggregated into results.csv / summary.csv / best.yaml (docs/sweeps.md)."""

from follow.sweep.core import ConfigResult, SweepSummary, run_sweep
from follow.sweep.executors import DaskCluster, LocalPool, open_executor
from follow.sweep.spec import ParamRange, SweepError, SweepSpec, parse_grid, parse_range

__all__ = ["ConfigResult", "DaskCluster", "LocalPool", "ParamRange", "SweepError", "SweepSpec", "SweepSummary",
           "open_executor", "parse_grid", "parse_range", "run_sweep"]
