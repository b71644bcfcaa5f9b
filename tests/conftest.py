"""Test-wide setup: one BLAS thread (numpy and OpenCV share 2 cores), and the repo's configs/."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MAVLINK20", "1")
