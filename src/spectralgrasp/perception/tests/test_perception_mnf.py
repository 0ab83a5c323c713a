"""MNF: same subspace as Spectral Python on a well-conditioned cube; survives a singular one."""

import numpy as np
import pytest
import scipy.linalg

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.mnf import MNFTransform, choose_components, fit_mnf_image


def _cube(seed=0, h=48, w=48, b=24, k=5):
    """Spatially smooth mixtures of k endmembers (signal) + white noise of band-dependent sigma."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w] / h
    ab = np.stack([np.sin(2 * np.pi * (f1 * xx + f2 * yy) + p) for f1, f2, p in rng.uniform(0, 1.5, (k, 3))], -1)
    signal = ab @ rng.normal(size=(k, b))
    noise = rng.normal(size=(h, w, b)) * rng.uniform(0.02, 0.1, b)
    return (signal + noise).astype(np.float32)


def test_mnf_matches_spectral_python_subspace():
    spectral = pytest.importorskip("spectral")
    cube = _cube()
    k = 5
    ours = fit_mnf_image(cube, np.zeros(cube.shape[:2], int), np.arange(cube.shape[2], dtype=float), n_components=k)
    spy = spectral.mnf(spectral.calc_stats(cube), spectral.noise_from_diffs(cube, direction="right"))
    spy_matrix = spy.get_reduction_transform(num=k)._A.T  # (B, k)
    angles_deg = np.degrees(scipy.linalg.subspace_angles(spy_matrix, ours.matrix))
    assert angles_deg.max() < 2.0, angles_deg
    # and the SNR ordering agrees with SPy's eigenvalues (lambda = SNR + 1), within the noise estimate
    np.testing.assert_allclose(ours.snr[:k], spy.napc.eigenvalues[:k] - 1, rtol=0.05)


def test_mnf_survives_singular_noise_where_spectral_python_fails():
    spectral = pytest.importorskip("spectral")
    cube = _cube(seed=1)
    cube[..., 3] = 0.5  # a clipped band: no signal, no noise
    cube[..., 7] = cube[..., 6]  # a duplicated band: zero noise along b6 - b7
    with pytest.raises(Exception):  # noqa: B017 (whatever Spectral Python raises: the point is that it fails)
        stats = spectral.calc_stats(cube)
        m = spectral.mnf(stats, spectral.noise_from_diffs(cube, direction="right"))
        a = m.get_reduction_transform(num=5)._A
        if not np.isfinite(a).all():
            raise FloatingPointError("SPy returned non-finite components")
    t = fit_mnf_image(cube, np.zeros(cube.shape[:2], int), np.arange(cube.shape[2], dtype=float), n_components=5)
    assert np.isfinite(t.matrix).all() and np.isfinite(t.snr).all()
    # The same subspace as SPy finds on the well-conditioned cube without the two bad bands: the
    # constant band only shifts the offset and the duplicate's loading adds to its twin's.
    keep = [i for i in range(cube.shape[2]) if i not in (3, 7)]
    folded = t.matrix.copy()
    folded[6] += folded[7]
    spy = spectral.mnf(
        spectral.calc_stats(cube[..., keep]), spectral.noise_from_diffs(cube[..., keep], direction="right")
    )
    angles_deg = np.degrees(scipy.linalg.subspace_angles(spy.get_reduction_transform(num=5)._A.T, folded[keep]))
    assert angles_deg.max() < 2.0, angles_deg


def test_mnf_apply_is_one_affine_map_and_round_trips():
    cube = _cube(seed=2)
    t = fit_mnf_image(cube, np.zeros(cube.shape[:2], int), np.arange(cube.shape[2], dtype=float))
    f = t.apply(cube)
    assert f.shape == cube.shape[:2] + (t.n_components,)
    # features are centred on the training mean and have ~unit noise variance per component
    np.testing.assert_allclose(f.reshape(-1, t.n_components).mean(axis=0), 0, atol=1e-3)
    back = MNFTransform.from_arrays(t.to_arrays())
    np.testing.assert_array_equal(back.apply(cube), f)
    with pytest.raises(FieldError, match="n_bands"):
        t.apply(cube[..., :-1])


def test_component_rule():
    snr = np.array([100.0, 50, 10, 2, 0.9, 0.5, 0.1])
    assert choose_components(snr)[0] == 4  # SNR >= 1
    assert choose_components(snr, max_components=2)[0] == 2
    assert choose_components(np.array([0.1, 0.01, 0.0, 0.0, 0.0]))[0] == 4  # at least 4 (MIN_COMPONENTS)
    assert choose_components(snr, 0.3)[0] == 2
    with pytest.raises(FieldError, match="n_components"):
        choose_components(snr, 99)
