"""Benchmarks of the fast backend (``make bench`` = ``python -m benchmarks``)."""
