"""Benchmarks behind `kescl bench tabulate|fit|render`: each times kescl against a reference in one run
and prints its figures as JSON lines (BENCHMARKS.md quotes them)."""

from kescl.bench.tabulate import bench_tabulation

__all__ = ["bench_tabulation"]
