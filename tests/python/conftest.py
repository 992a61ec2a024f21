"""Shared fixtures: where the data and the built layermesh live (testpaths.py)."""
from testpaths import ROOT, data_dir, layermesh_bin  # noqa: F401 (the test modules import them from here)
