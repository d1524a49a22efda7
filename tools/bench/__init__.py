"""Benchmarks: `python -m tools.bench [NAME ...] [--quick]` prints tables and writes runs/bench/*.json."""
