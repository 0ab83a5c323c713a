"""Unusable references and wrong file kinds are refused with a clear error, not an empty cube."""

import numpy as np
import pytest

from spectralgrasp.cube.cubefile import read_cube
from spectralgrasp.cube.radiometry import calibrate_radiometry
from spectralgrasp.cube.scanfile import write_scan
from spectralgrasp.cube.tests.test_files_io import _scan
from spectralgrasp.errors import CalibrationError, CubeFormatError


def test_saturated_white_is_refused():
    s = _scan()
    white = np.full_like(s.white, 4095)
    with pytest.raises(CalibrationError, match="'white' and 'dark'.*unusable"):
        calibrate_radiometry(s.dark, white, 4095)


def test_white_darker_than_dark_is_refused():
    s = _scan()
    with pytest.raises(CalibrationError, match="unusable"):
        calibrate_radiometry(s.white, s.dark, 4095)  # swapped


def test_a_few_bad_elements_are_accepted():
    s = _scan()
    white = s.white.copy()
    white[:, 0, :2] = s.dark[0, 0, :2]  # two dead elements
    cal = calibrate_radiometry(s.dark, white, 4095)
    assert cal.dead.sum() == 2


def test_reading_a_raw_scan_as_a_cube_says_what_to_do(tmp_path):
    write_scan(tmp_path / "scan.h5", _scan())
    with pytest.raises(CubeFormatError, match="raw scan.*reconstruct"):
        read_cube(tmp_path / "scan.h5")
