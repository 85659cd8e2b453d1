"""Headless Chromium (Debian's: no browser download) driven by Playwright."""

from __future__ import annotations

import os

import pytest

from app.testing import CHROMIUM, launch

__all__ = ["CHROMIUM", "launch", "needs_chromium"]

# In CI (CI=true) a missing browser is a failure, not a skip: .ci/run installs it.
needs_chromium = pytest.mark.skipif(
    not os.path.exists(CHROMIUM) and os.environ.get("CI") != "true",
    reason="Debian chromium is not installed (apt-get install -y chromium; .ci/run installs it)")

