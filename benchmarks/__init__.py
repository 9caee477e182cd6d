"""Benchmarks: `make bench` or `python -m benchmarks [--quick]`. Numbers, never test assertions."""
