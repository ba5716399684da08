"""Fixtures for calibration: cell configs in a temp folder (helpers in cal_helpers.py)."""

import pytest

from benchmarks.calib import make_cells


@pytest.fixture(scope="session")
def cells(tmp_path_factory):
    """{'nominal', 'true', 'servo'}: the nominal config, the one with the right base
    displaced (where the twin's base really is) and the one with the known servo section."""
    return make_cells(tmp_path_factory.mktemp("cells"))
