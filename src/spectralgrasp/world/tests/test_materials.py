"""Tests of the material library (fibres x dyes, backgrounds, Spectralon) and the NCM classifier."""

import time

import numpy as np
import pytest

from spectralgrasp.world import materials as mat
from spectralgrasp.world.spectral_angle import fit_class_means

WL = mat.WAVELENGTH_NM
VNIR = WL[(WL >= 400) & (WL <= 1000)]
BLACKS = ("linen", "wool", "silk", "acetate")


def at(r, nm):
    return r[np.argmin(np.abs(WL - nm))]


@pytest.mark.parametrize("fibre", mat.FIBRES)
@pytest.mark.parametrize("dye", mat.DYES)
def test_spectra_valid_and_deterministic(fibre, dye):
    r = mat.reflectance(fibre, dye, WL)
    assert r.shape == WL.shape and r.dtype == np.float64
    assert np.all(np.isfinite(r)) and r.min() >= 0 and r.max() <= 1
    np.testing.assert_array_equal(r, mat.reflectance(fibre, dye, WL.copy()))
    v = mat.sample_variation(np.random.default_rng(3), "realistic")
    np.testing.assert_array_equal(mat.reflectance(fibre, dye, WL, v), mat.reflectance(fibre, dye, WL, v))


@pytest.mark.parametrize("fibre", mat.FIBRES)
def test_colours(fibre):
    vis = (WL >= 420) & (WL <= 680)
    white, black = (mat.reflectance(fibre, d, WL) for d in ("white", "black"))
    assert white[vis].min() > black[vis].max()
    assert black[vis].max() < 0.1 and white[vis].mean() > 0.5  # wool: yellowish
    yellow, blue = (mat.reflectance(fibre, d, WL) for d in ("yellow", "blue"))
    assert at(yellow, 580) > at(yellow, 450)
    assert at(blue, 450) > at(blue, 580)


@pytest.mark.parametrize("fibre", ["linen", "wool", "silk", "acetate", "cotton"])
def test_water_bands_deepen_with_moisture(fibre):
    dry, wet = (mat.reflectance(fibre, "black", WL, mat.SampleVariation(moisture_regain_pct=p)) for p in (2, 20))
    assert at(wet, 970) < at(dry, 970)
    assert at(wet, 1450) < at(dry, 1450)
    # and moisture_scale does the same through the ASTM default
    assert at(mat.reflectance(fibre, "white", WL, mat.SampleVariation(moisture_scale=1.5)), 1450) < at(
        mat.reflectance(fibre, "white", WL), 1450
    )


def test_black_nir_edges_follow_dye_class():
    # organic blacks turn transparent in the NIR; carbon black stays dark
    for f in BLACKS:
        r = mat.reflectance(f, "black", WL)
        assert at(r, 600) < 0.1 and at(r, 1000) > 0.5
    cb = mat.reflectance("acetate", "black", WL, mat.SampleVariation(dye_class="carbon_black"))
    assert cb.max() < 0.15
    # disperse (acetate) turns transparent before metal-complex (wool)
    assert at(mat.reflectance("acetate", "black", WL), 800) > at(mat.reflectance("wool", "black", WL), 800)


def test_variation_effects():
    base = mat.reflectance("cotton", "blue", WL)
    assert at(mat.reflectance("cotton", "blue", WL, mat.SampleVariation(dye_load=2.0)), 600) < at(base, 600)
    glossy = mat.reflectance("silk", "black", WL, mat.SampleVariation(gloss=0.1))
    assert np.all(glossy[WL < 700] > mat.reflectance("silk", "black", WL)[WL < 700])
    soiled = mat.reflectance("cotton", "white", WL, mat.SampleVariation(soiling=0.5))
    assert at(soiled, 550) < at(mat.reflectance("cotton", "white", WL), 550)
    assert mat.default_gloss("silk") > mat.default_gloss("wool")
    assert 0 < mat.weave_contrast("linen") < 1


def test_blend_is_between_components():
    r_blend = at(mat.reflectance("pes_viscose_50_50", "white", WL), 1490)
    r_pes = at(mat.reflectance("polyester", "white", WL), 1490)
    assert mat.dye_class_of("pes_viscose_50_50") == ("disperse", "reactive")
    assert r_blend < r_pes  # viscose brings the cellulose O-H + water band


def test_class_names_and_ids():
    assert len(mat.CLASS_NAMES) == len(mat.FIBRES) * len(mat.DYES)
    for f in mat.FIBRES:
        for d in mat.DYES:
            assert mat.CLASS_NAMES[mat.material_id(f, d)] == f"{f}/{d}"


def test_bad_inputs():
    with pytest.raises(ValueError, match="linen"):
        mat.reflectance("denim", "black", WL)
    with pytest.raises(ValueError, match="black"):
        mat.material_id("linen", "red")
    with pytest.raises(ValueError, match="380-1720"):
        mat.reflectance("linen", "black", np.array([350.0, 500.0]))
    with pytest.raises(ValueError, match="380-1720"):
        mat.reflectance("linen", "black", np.array([500.0, 2000.0]))
    with pytest.raises(ValueError, match="soiling"):
        mat.SampleVariation(soiling=1.5)
    with pytest.raises(ValueError, match="dye_class"):
        mat.SampleVariation(dye_class="natural")
    with pytest.raises(ValueError, match="realistic"):
        mat.sample_variation(np.random.default_rng(0), "nightmare")
    with pytest.raises(ValueError, match="table"):
        mat.background_reflectance("floor", WL)
    with pytest.raises(ValueError, match="R90"):
        mat.spectralon_reflectance(WL, "R99")


def test_sample_variation_reproducible_and_spread():
    a = [mat.sample_variation(np.random.default_rng(7)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(0)
    loads = [mat.sample_variation(rng, "realistic").dye_load for _ in range(400)]
    easy = [mat.sample_variation(rng, "easy").dye_load for _ in range(400)]
    assert np.std(np.log(loads)) > np.std(np.log(easy))


def test_reference_spectra():
    r90 = mat.spectralon_reflectance(WL, "R90")
    assert 0.85 < r90.mean() < 1.0 and np.all(np.isfinite(r90))
    r55 = mat.spectralon_reflectance(WL, "R55_SiSu")  # stored in percent by hylite
    assert 0.3 < r55.mean() < 0.7
    for name in ("table", "cardboard", "bin", "wood", "white_board"):
        bg = mat.background_reflectance(name, WL)
        assert bg.shape == WL.shape and np.all((bg >= 0) & (bg <= 1)) and np.all(np.isfinite(bg))


def test_fast():
    wl = np.linspace(400, 1000, 300)
    rng = np.random.default_rng(0)
    mat.reflectance("acetate_viscose_10_90", "black", wl)  # warm the cache
    vs = [mat.sample_variation(rng) for _ in range(200)]
    t = time.perf_counter()
    for v in vs:
        mat.reflectance("acetate_viscose_10_90", "black", wl, v)
    assert (time.perf_counter() - t) / len(vs) < 1e-3


def _ncm_accuracy(difficulty, seed=0, n_fit=8, n_test=60, wl=VNIR):
    """Nearest-class-mean by spectral angle on noise-free spectra of the four black textiles."""
    rng = np.random.default_rng(seed)

    def draw(n):
        x = [mat.reflectance(f, "black", wl, mat.sample_variation(rng, difficulty)) for f in BLACKS for _ in range(n)]
        return np.array(x), np.repeat(BLACKS, n)

    means = fit_class_means(*draw(n_fit))
    x, y = draw(n_test)
    return float(np.mean(means.predict(x) == y))


def test_ncm_blacks_vnir_easy_is_perfect():
    assert _ncm_accuracy("easy") == 1.0


def test_ncm_blacks_swir_realistic_is_perfect():
    swir = WL[(WL >= 900) & (WL <= 1700)]
    assert _ncm_accuracy("realistic", wl=swir) == 1.0


def test_ncm_blacks_vnir_realistic_regression():
    # Measured 0.842 for seed 0 (finding, not tuned away): in VNIR the blacks differ mainly by their dye
    # class's NIR edge (assumed 730/750/770/800 nm), and the assumed +-10 nm recipe spread within a
    # class overlaps those 20-30 nm spacings; see docs/materials.md.
    acc = _ncm_accuracy("realistic")
    print(f"NCM spectral-angle accuracy, VNIR, realistic, noise-free: {acc:.3f}")
    assert acc > 0.80  # measured 0.842


@pytest.mark.xfail(
    strict=True,
    reason="finding: VNIR realistic NCM accuracy is ~0.84, not 1.0 "
    "(NIR-edge recipe spread vs class spacing); docs/materials.md",
)
def test_ncm_blacks_vnir_realistic_is_perfect():
    assert _ncm_accuracy("realistic") == 1.0
