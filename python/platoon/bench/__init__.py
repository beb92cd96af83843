"""Benchmarks: the core beside NumPy implementations of the same work, in one process.

``platoon bench`` (or ``python benches/bench_step.py`` / ``bench_laser.py``) runs them with
OpenBLAS limited to one thread, whose idle workers would otherwise spin on the second core.
"""
