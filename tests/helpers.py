"""The tests' helpers: the ones the benchmarks share live in ``app.testing``."""

from app.testing import ROOT, Serve, fintwin, free_port, until, wait_for

__all__ = ["ROOT", "Serve", "fintwin", "free_port", "until", "wait_for"]
