"""Shared pytest setup: make ``tests/oracles.py`` importable and keep BLAS single-threaded."""

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(__file__))
