"""Speed and accuracy benchmarks (not tests). Each ``bench_*.py`` module prints a table.

Run one: ``.venv/bin/python -m benchmarks.bench_shape``; run all: ``make bench``.
"""
