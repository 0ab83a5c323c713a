"""Camera (table frame) -> robot base calibration recovers a known transform from noisy pairs."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spectralgrasp.errors import CalibrationError
from spectralgrasp.motion.calibration import RobotCalibration, fit_table_to_robot, load_robot_calibration, parse_points


def _truth():
    R = Rotation.from_euler("zyx", [172.0, 1.5, -0.8], degrees=True).as_matrix()
    t = np.array([420.0, -35.0, -12.0])
    return R, t


def _marks(n, rng):
    # Marks on the table (z ~ 0, a few mm of relief), spread over the field of view.
    return np.column_stack([rng.uniform(-200, 200, n), rng.uniform(-150, 150, n), rng.uniform(0, 5, n)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_a_known_transform_from_noisy_points(seed):
    rng = np.random.default_rng(seed)
    R, t = _truth()
    P = _marks(12, rng)
    sigma = 0.3  # mm per axis: a careful touch-up with the tool centre
    Q = P @ R.T + t + rng.normal(0, sigma, P.shape)
    cal = fit_table_to_robot(P, Q)
    angle = Rotation.from_matrix(cal.rotation @ R.T).magnitude()
    assert np.degrees(angle) < 0.2
    assert np.linalg.norm(cal.translation_mm - t) < 1.0
    # The residual is what the noise predicts (sigma * sqrt(3 - 6/n)), not zero and not more.
    assert 0.4 * sigma * np.sqrt(3 - 6 / 12) < cal.rms_residual_mm < 1.6 * sigma * np.sqrt(3 - 6 / 12)
    # And the fit maps new table points to within the noise of the truth.
    test = _marks(50, rng)
    assert np.abs(cal.table_to_robot(test) - (test @ R.T + t)).max() < 1.5
    assert np.allclose(cal.robot_to_table(cal.table_to_robot(test)), test)


def test_a_mismatched_pair_shows_in_the_residual():
    rng = np.random.default_rng(5)
    R, t = _truth()
    P = _marks(10, rng)
    Q = P @ R.T + t
    Q[3] += [25.0, 0.0, 0.0]  # a pair swapped or mis-touched
    cal = fit_table_to_robot(P, Q)
    assert cal.max_residual_mm > 10.0 and int(np.argmax(cal.points[:, 6])) == 3


def test_collinear_or_too_few_points_are_refused():
    P = np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 0, 0]], float)
    with pytest.raises(CalibrationError, match="collinear"):
        fit_table_to_robot(P, P + 1)
    with pytest.raises(CalibrationError, match="at least 3"):
        fit_table_to_robot(P[:2], P[:2])
    with pytest.raises(CalibrationError, match="robot_mm"):
        parse_points({"table_mm": [[0, 0, 0]]})


def test_save_and_load_round_trip(tmp_path):
    rng = np.random.default_rng(9)
    R, t = _truth()
    P = _marks(6, rng)
    cal = fit_table_to_robot(*parse_points({"table_mm": P.tolist(), "robot_mm": (P @ R.T + t).tolist()})[:2])
    cal.save(tmp_path / "robot.json")
    back = load_robot_calibration(tmp_path / "robot.json")
    assert isinstance(back, RobotCalibration)
    assert np.allclose(back.rotation, cal.rotation) and np.allclose(back.translation_mm, cal.translation_mm)
    assert back.n_points == 6 and back.points.shape == (6, 7)
    (tmp_path / "bad.json").write_text('{"format": "other"}')
    with pytest.raises(CalibrationError, match="format"):
        load_robot_calibration(tmp_path / "bad.json")


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(4, 20))
def test_noise_free_pairs_give_the_transform_exactly(seed, n):
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=seed).as_matrix()
    t = rng.uniform(-1000, 1000, 3)
    P = _marks(n, rng)
    cal = fit_table_to_robot(P, P @ R.T + t)
    assert np.allclose(cal.rotation, R, atol=1e-9) and np.allclose(cal.translation_mm, t, atol=1e-6)
    assert cal.rms_residual_mm < 1e-6 and np.linalg.det(cal.rotation) > 0


def _pairs(n=10, noise_mm=0.2, seed=0):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(-140, 140, n), rng.uniform(-230, 240, n), rng.uniform(0, 20, n)])
    R = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    Q = P @ R.T + np.array([-280.0, 0.0, 0.0]) + rng.normal(0, noise_mm, P.shape)
    return P, Q


def test_calibrate_keeps_a_good_fit_and_names_the_pairs_it_drops():
    from spectralgrasp.motion.calibration import calibrate

    P, Q = _pairs()
    cal, dropped = calibrate(P, Q)
    assert dropped == [] and cal.rms_residual_mm < 0.5
    Q2 = Q.copy()
    Q2[4] += [60.0, -40.0, 0.0]  # one pair touched at the wrong mark
    cal2, dropped2 = calibrate(P, Q2)
    assert dropped2 == [4] and cal2.n_points == 9 and cal2.rms_residual_mm < 0.5


def test_calibrate_refuses_wrong_units_a_mirrored_frame_and_a_bad_residual():
    from spectralgrasp.errors import CalibrationError
    from spectralgrasp.motion.calibration import calibrate

    P, Q = _pairs()
    with pytest.raises(CalibrationError, match="metres"):
        calibrate(P, Q / 1000.0)  # robot points in metres
    mirrored = Q.copy()
    mirrored[:, 1] = -mirrored[:, 1]  # the robot's y axis flipped
    with pytest.raises(CalibrationError, match="mirrored"):
        calibrate(P, mirrored)
    noisy = _pairs(noise_mm=4.0)[1]
    with pytest.raises(CalibrationError, match="over the tolerance"):
        calibrate(P, noisy)
    calibrate(P, noisy, max_rms_mm=20.0)  # a looser tolerance, said explicitly, accepts it
    with pytest.raises(CalibrationError, match="max_rms_mm"):
        calibrate(P, Q, max_rms_mm=float("nan"))


def test_a_calibration_file_over_the_tolerance_is_refused_when_loaded(tmp_path):
    from spectralgrasp.errors import CalibrationError
    from spectralgrasp.motion.calibration import load_robot_calibration

    P, Q = _pairs(noise_mm=4.0)
    cal = fit_table_to_robot(P, Q)  # unchecked: as an old file, or one written by hand
    cal.save(tmp_path / "robot.json")
    with pytest.raises(CalibrationError, match="rms_residual_mm"):
        load_robot_calibration(tmp_path / "robot.json")
    assert load_robot_calibration(tmp_path / "robot.json", max_rms_mm=None).n_points == 10
