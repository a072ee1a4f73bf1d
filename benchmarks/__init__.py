"""Benchmarks: scripts that print figures (``make bench`` runs every ``bench_*.py``)."""
