"""Benchmarks: speed measured as ratios against peers within one run (never asserted by tests)."""
