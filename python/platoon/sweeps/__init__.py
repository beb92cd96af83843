"""Sweeps: parameter studies of many rollouts, on this machine or a Dask cluster, resumable.

:class:`Sweep` (or a sweep file, :func:`load_sweep`) describes the study; :func:`sweep` runs
it into a directory of Parquet files, one per chunk of rollouts, as they finish;
:func:`read_table` reads them back; :func:`platoon.plot.sweep_figure` draws them. See
``docs/sweep.md``.
"""

from __future__ import annotations

from .axes import AxisSpec, Geomspace, Integers, Linspace, LogUniform, Range, Uniform, Values
from .description import Keep, Plan, PlotSpec, Sweep, builtin_sweeps, load_sweep
from .run import ChunkResult, SweepInterrupted, SweepResult, failed_rollouts, sweep
from .store import load_arrays, read_failed, read_manifest, read_table

__all__ = [
    "AxisSpec",
    "ChunkResult",
    "Geomspace",
    "Integers",
    "Keep",
    "Linspace",
    "LogUniform",
    "Plan",
    "PlotSpec",
    "Range",
    "Sweep",
    "SweepInterrupted",
    "SweepResult",
    "Uniform",
    "Values",
    "builtin_sweeps",
    "failed_rollouts",
    "load_arrays",
    "load_sweep",
    "read_failed",
    "read_manifest",
    "read_table",
    "sweep",
]
