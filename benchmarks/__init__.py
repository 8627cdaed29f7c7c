"""The benchmark scripts, studies and records (benchmarks/README.md is the index).

A package so that tests and the scripts themselves import their helpers as modules
(``from benchmarks.speed.bench_planner import main``); every script also runs on its own,
``python benchmarks/<folder>/<script>.py`` from the repository root.
"""
