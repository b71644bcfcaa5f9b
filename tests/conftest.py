"""Test-wide setup: one BLAS thread (numpy and OpenCV share 2 cores), MAVLink 2, and a set-up cache of the
session's own (sitl_mock/setup_cache.py), so that the tests neither read a user's entries nor leave any behind;
processes the tests start inherit it."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MAVLINK20", "1")

if "OFLOW_SETUP_CACHE" not in os.environ:
    _SETUP_CACHE = tempfile.mkdtemp(prefix="oflow-setup-cache-")
    os.environ["OFLOW_SETUP_CACHE"] = _SETUP_CACHE
    atexit.register(shutil.rmtree, _SETUP_CACHE, ignore_errors=True)
