"""The solver of commit 12e55c654e56, built by :mod:`benchmarks.baseline`."""
