"""Textile scenes: layouts, top-most labels, reproducibility, spectra."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from scipy.spatial import cKDTree

from spectralgrasp.cube.geometry import ExactModel, PrismGeometry, default_grid
from spectralgrasp.errors import FieldError
from spectralgrasp.sim.scene import Scene
from spectralgrasp.world import materials
from spectralgrasp.world.scenes import SceneConfig, make_samples, make_scene

WL = np.linspace(400.0, 1000.0, 24)
GRID = default_grid(ExactModel(PrismGeometry()))


@pytest.fixture(scope="module")
def discrete():
    return make_scene(seed=11, layout="discrete")


@pytest.fixture(scope="module")
def cluttered():
    return make_scene(seed=12, layout="cluttered")


def _boundary_points(poly: np.ndarray, step_mm: float = 0.2) -> np.ndarray:
    a, b = poly, np.roll(poly, -1, axis=0)
    out = []
    for p, q in zip(a, b):
        n = max(int(np.ceil(np.hypot(*(q - p)) / step_mm)), 1)
        out.append(p + np.linspace(0, 1, n, endpoint=False)[:, None] * (q - p))
    return np.concatenate(out)


def _piece_polys(p):
    return [q for q in (p.front_mm, p.back_mm) if q.shape[0] >= 3]


def _inside_any(polys, pts):
    inside = np.zeros(len(pts), bool)
    for q in polys:
        inside |= MplPath(q).contains_points(pts)
    return inside


def test_is_a_scene(discrete):
    assert isinstance(discrete, Scene)
    r = discrete.reflectance_at(np.array([0.0, 1e4]), np.array([0.0, 1e4]), WL)
    assert r.dtype == np.float32 and r.shape == (2, WL.size)
    table = materials.background_reflectance("table", WL)
    np.testing.assert_allclose(r[1], table, rtol=1e-6)  # far outside: the table


def test_placement_area_is_inside_the_default_grid():
    x0, x1, y0, y1 = SceneConfig().area_mm
    assert GRID.x_mm[0] < x0 and x1 < GRID.x_mm[-1] and GRID.y_mm[0] < y0 and y1 < GRID.y_mm[-1]


def test_discrete_has_no_overlap_and_keeps_the_gap(discrete):
    gap = discrete.config.min_gap_mm
    pts = [np.concatenate([_boundary_points(q) for q in _piece_polys(p)]) for p in discrete.pieces]
    trees = [cKDTree(p) for p in pts]
    least = np.inf
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            least = min(least, trees[i].query(pts[j])[0].min())
            # no boundary point of one piece inside another
            assert not _inside_any(_piece_polys(discrete.pieces[i]), pts[j]).any()
    assert least >= gap - 0.2  # boundary sampling step
    gt = discrete.ground_truth(GRID.x_mm, GRID.y_mm)
    assert gt.layer_count.max() == 1
    np.testing.assert_allclose(gt.visible_fraction, 1.0)
    assert len(discrete.pieces) == SceneConfig().n_pieces_discrete
    assert set(np.unique(gt.instance_id)) == set(range(-1, len(discrete.pieces)))


def test_cluttered_top_most_labels(cluttered):
    gt0 = cluttered.ground_truth(GRID.x_mm, GRID.y_mm)
    assert gt0.layer_count.max() >= 3, "a cluttered scene stacks pieces"
    assert (gt0.visible_fraction < 0.999).sum() >= 3, "pieces hide one another"
    # Independent top-most rule: the highest layer whose polygon contains the point.
    pieces = sorted(cluttered.pieces, key=lambda p: p.layer)
    allv = np.concatenate([p.footprint_mm for p in pieces])
    xs = np.linspace(allv[:, 0].min(), allv[:, 0].max(), 220)
    ys = np.linspace(allv[:, 1].min(), allv[:, 1].max(), 260)
    gt = cluttered.ground_truth(xs, ys)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    expected = np.full(len(pts), -1)
    for p in pieces:
        expected[_inside_any(_piece_polys(p), pts)] = p.instance_id
    edges = cKDTree(np.concatenate([_boundary_points(q, 0.1) for p in pieces for q in _piece_polys(p)]))
    near_edge = edges.query(pts)[0] < 0.5  # raster cells are 0.25 mm
    got = gt.instance_id.ravel()
    assert np.all(got[~near_edge] == expected[~near_edge])
    cls = np.array([p.class_id for p in pieces])
    np.testing.assert_array_equal(
        gt.class_id.ravel()[~near_edge], np.where(expected >= 0, cls[expected], -1)[~near_edge]
    )
    # A point inside two pieces of different classes, far from every edge: the upper one wins, in
    # the labels and in the spectrum.
    spectra = cluttered.surface_spectra(WL)
    checked = 0
    far = edges.query(pts)[0] > 2.0
    for k in np.flatnonzero(far & (gt.layer_count.ravel() >= 2)):
        stack = gt.instance_stack.reshape(-1, gt.instance_stack.shape[-1])[k]
        top, below = stack[0], stack[1]
        if gt.back_side.ravel()[k] or cls[top] == cls[below]:
            continue
        assert top == expected[k] and cluttered.pieces[top].layer > cluttered.pieces[below].layer
        r = cluttered.reflectance_at(pts[k : k + 1, 0], pts[k : k + 1, 1], WL)[0].astype(float)

        def angle(a, b):
            return np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))

        assert angle(r, spectra[top]) < angle(r, spectra[below])
        checked += 1
        if checked >= 20:
            break
    assert checked >= 5


def test_instance_stack_and_heights(cluttered):
    gt = cluttered.ground_truth(GRID.x_mm, GRID.y_mm)
    np.testing.assert_array_equal(gt.instance_stack[..., 0], gt.instance_id)
    np.testing.assert_array_equal((gt.instance_stack >= 0).sum(-1), gt.layer_count)
    # the stack is ordered from the top down
    s = gt.instance_stack
    layers = np.array([p.layer for p in cluttered.pieces])
    both = (s[..., 0] >= 0) & (s[..., 1] >= 0)
    assert np.all(layers[s[..., 0][both]] > layers[s[..., 1][both]])
    # a piece lying on another one is raised by at least one ply above that one's underside
    t = cluttered.config.fabric_thickness_mm
    z = np.array([p.z_mm for p in cluttered.pieces])
    for k in range(s.shape[-1] - 1):
        pair = (s[..., k] >= 0) & (s[..., k + 1] >= 0)
        above, below = s[..., k][pair], s[..., k + 1][pair]
        assert np.all(z[above] >= z[below] + t - 1e-6)
    # visible fraction agrees with the pixel count on the grid (to the grid's resolution)
    dy, dx = GRID.pixel_mm
    vis_px = np.bincount(gt.instance_id[gt.instance_id >= 0], minlength=len(cluttered.pieces)) * dx * dy
    big = gt.visible_area_mm2 > 200
    np.testing.assert_allclose(vis_px[big], gt.visible_area_mm2[big], rtol=0.1)
    assert np.all((gt.visible_fraction >= 0) & (gt.visible_fraction <= 1))


def test_stacked_heights_accumulate_ply_by_ply():
    """Without folds, a piece's underside is the top of the highest stack it lies on: over every
    point of the piece, the underside of the piece directly below it there plus one ply (0 where it
    touches only the table). Checked on the scene's own raster (cell centres), from the labels'
    instance stacks alone, so heights must add up through 5-8 plies, not stop at one."""
    cfg = SceneConfig(fold_probability=0.0)
    scene = make_scene(seed=12, layout="cluttered", config=cfg)
    assert not any(p.folded for p in scene.pieces)
    x0, x1, y0, y1 = cfg.area_mm
    r = cfg.raster_mm
    xs, ys = np.arange(x0 + r / 2, x1, r), np.arange(y0 + r / 2, y1, r)
    s = scene.ground_truth(xs, ys).instance_stack
    assert s.shape[-1] >= 4, "the scene should stack at least four plies somewhere"
    t, n = cfg.fabric_thickness_mm, len(scene.pieces)
    z = np.array([p.z_mm for p in scene.pieces])
    expected = np.zeros(n)
    for k in range(s.shape[-1] - 1):
        pair = (s[..., k] >= 0) & (s[..., k + 1] >= 0)
        np.maximum.at(expected, s[..., k][pair], z[s[..., k + 1][pair]] + t)
    np.testing.assert_allclose(z, expected, atol=1e-6)
    assert z.max() >= (s.shape[-1] - 1) * t - 1e-6  # the highest stack is that many plies up


def test_same_seed_is_bit_identical_different_seeds_differ():
    # 8 pieces: enough for overlaps, stacks and folds, and 3x faster than a full scene (this test
    # runs for every surviving mutant of the scene generator: docs/mutation.md)
    pts_x = np.random.default_rng(0).uniform(-140, 140, 2000)
    pts_y = np.random.default_rng(1).uniform(-230, 240, 2000)
    for layout in ("discrete", "cluttered"):
        a, b = make_scene(seed=5, layout=layout, n_pieces=8), make_scene(seed=5, layout=layout, n_pieces=8)
        assert a.to_dict() == b.to_dict()
        ga, gb = a.ground_truth(GRID.x_mm, GRID.y_mm), b.ground_truth(GRID.x_mm, GRID.y_mm)
        for name in ("class_id", "instance_id", "layer_count", "instance_stack", "back_side", "visible_fraction"):
            np.testing.assert_array_equal(getattr(ga, name), getattr(gb, name))
        assert np.array_equal(a.reflectance_at(pts_x, pts_y, WL), b.reflectance_at(pts_x, pts_y, WL))
        c = make_scene(seed=6, layout=layout, n_pieces=8)
        assert c.to_dict() != a.to_dict()
        assert not np.array_equal(c.ground_truth(GRID.x_mm, GRID.y_mm).instance_id, ga.instance_id)


def test_folded_corner_shows_the_back():
    scene = make_scene(seed=3, config=SceneConfig(fold_probability=1.0), fibres=("linen",), dyes=("blue",), n_pieces=4)
    assert all(p.folded for p in scene.pieces)
    gt = scene.ground_truth(GRID.x_mm, GRID.y_mm)
    assert gt.back_side.any()
    d, g = scene._spectra(WL)
    front, back = d[0], d[1]
    assert np.mean(back) > np.mean(front)  # less dye on the back: a lighter shade
    for p in scene.pieces:
        # the folded corner is gone from the front and lies on the piece (area conserved)
        from spectralgrasp.world.scenes import polygon_area

        np.testing.assert_allclose(
            polygon_area(p.front_mm) + polygon_area(p.back_mm), polygon_area(p.footprint_mm), rtol=1e-9
        )
        assert gt.visible_fraction[p.instance_id] == pytest.approx(1.0)


def test_same_physical_sample_in_two_scenes():
    pool = make_samples(0, ("silk", "wool"), ("black",), n_per_class=3)
    a = make_scene(seed=1, samples=pool[:4])
    b = make_scene(seed=2, samples=pool[2:])
    sa = {p.sample_id: i for i, p in enumerate(a.pieces)}
    sb = {p.sample_id: i for i, p in enumerate(b.pieces)}
    shared = set(sa) & set(sb)
    assert shared == {pool[2].sample_id, pool[3].sample_id}
    spa, spb = a.surface_spectra(WL), b.surface_spectra(WL)
    for sid in shared:
        np.testing.assert_array_equal(spa[sa[sid]], spb[sb[sid]])
    with pytest.raises(FieldError, match="samples"):
        make_scene(seed=1, samples=[pool[0], pool[0]])


def test_texture_varies_within_a_piece_but_keeps_its_shape():
    scene = make_scene(seed=4, fibres=("linen",), dyes=("yellow",), n_pieces=1)
    p = scene.pieces[0]
    rng = np.random.default_rng(0)
    pts = p.front_mm.mean(0) + rng.uniform(-10, 10, (400, 2))
    pts = pts[MplPath(p.front_mm).contains_points(pts)]
    r = scene.reflectance_at(pts[:, 0], pts[:, 1], WL).astype(float)
    brightness = r.mean(1)
    assert brightness.std() / brightness.mean() > 0.01  # weave + wrinkles
    # linen has no gloss: the texture is multiplicative, so all spectra have one shape
    shape = r / r.mean(1, keepdims=True)
    assert np.abs(shape - shape.mean(0)).max() < 1e-4


def test_errors():
    with pytest.raises(FieldError, match="layout"):
        make_scene(layout="heap")
    with pytest.raises(FieldError, match="n_pieces"):
        make_scene(seed=0, n_pieces=80, config=SceneConfig(max_placement_attempts=200, placement_restarts=1))
    with pytest.raises(FieldError, match="fibres"):
        make_scene(fibres=("kevlar",))
    with pytest.raises(FieldError, match="min_gap_mm"):
        SceneConfig(min_gap_mm=-1)


# --- the contract, from the mutation run's survivors (docs/mutation.md) -------------------------


def _hand_scene(polys, config=None, fibre="linen", dye="blue", backs=None, yaws=None, variation=None):
    """A scene of hand-placed square-ish pieces: polys[i] is piece i's front (layer i), backs[i]
    its folded flap or None. No generator involved, so every label and height is known exactly."""
    from spectralgrasp.world.scenes import PhysicalSample, TextilePiece, TextileScene

    config = config or SceneConfig(area_mm=(-40.0, 40.0, -40.0, 40.0))
    backs = backs or [None] * len(polys)
    yaws = yaws or [0.0] * len(polys)
    pieces, samples = [], {}
    for i, (front, back, yaw) in enumerate(zip(polys, backs, yaws)):
        front = np.asarray(front, dtype=np.float64)
        back = np.zeros((0, 2)) if back is None else np.asarray(back, dtype=np.float64)
        sid = f"H{i}"
        var = variation or materials.SampleVariation()
        samples[sid] = PhysicalSample(
            sid, fibre, dye, materials.material_id(fibre, dye), var, front - front.mean(0), 0.5, 100 + i
        )
        pieces.append(
            TextilePiece(
                i,
                sid,
                fibre,
                dye,
                materials.material_id(fibre, dye),
                var,
                float(front[:, 0].mean()),
                float(front[:, 1].mean()),
                0.0,
                yaw,
                i,
                front,
                front,
                back,
                None,
            )
        )
    wrinkles = np.zeros((len(polys), 3, 4))
    return TextileScene(pieces, samples, config, wrinkles, seed=None, layout="cluttered")


def _square(x0, y0, side):
    return [[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]]


def test_rasterise_stacks_labels_heights_and_areas_of_hand_placed_pieces():
    # A (layer 0) 0..20, B (1) 10..30 lying on A, C (2) 15..25 lying on B; on a 0.25 mm raster the
    # axis-aligned squares are exact: 400 mm2 each, overlaps 100 mm2 (A-B) and 100 mm2 (B-C).
    scene = _hand_scene([_square(0, 0, 20), _square(10, 10, 20), _square(15, 15, 10)])
    t = scene.config.fabric_thickness_mm
    np.testing.assert_allclose([p.z_mm for p in scene.pieces], [0.0, t, 2 * t])
    xs = np.array([5.0, 12.0, 17.0, 27.0, 35.0])
    gt = scene.ground_truth(xs, xs)
    diag = np.arange(xs.size)
    np.testing.assert_array_equal(gt.instance_id[diag, diag], [0, 1, 2, 1, -1])
    np.testing.assert_array_equal(gt.layer_count[diag, diag], [1, 2, 3, 1, 0])
    np.testing.assert_array_equal(
        gt.instance_stack[diag, diag], [[0, -1, -1], [1, 0, -1], [2, 1, 0], [1, -1, -1], [-1, -1, -1]]
    )
    cls = materials.material_id("linen", "blue")
    np.testing.assert_array_equal(gt.class_id[diag, diag], [cls, cls, cls, cls, -1])
    np.testing.assert_allclose(gt.full_area_mm2, [400, 400, 100])
    np.testing.assert_allclose(gt.visible_area_mm2, [300, 300, 100])
    np.testing.assert_allclose(gt.visible_fraction, [0.75, 0.75, 1.0])
    assert not gt.back_side.any()
    np.testing.assert_array_equal(gt.instance_class, [cls] * 3)
    assert gt.instance_sample == ("H0", "H1", "H2")
    np.testing.assert_array_equal(scene.surface_index(xs, xs), [0, 2, 4, 2, -1])
    np.testing.assert_array_equal(gt.x_mm, xs)
    np.testing.assert_array_equal(gt.y_mm, xs)
    # the raster is aligned to the outline: 0.1 mm inside an edge is the piece, 0.1 mm outside is not
    e = np.array([-0.1, 0.1, 19.9, 20.1])
    np.testing.assert_array_equal(scene.surface_index(e, np.full(4, 5.0)), [-1, 0, 0, -1])
    np.testing.assert_array_equal(scene.surface_index(np.full(4, 5.0), e), [-1, 0, 0, -1])
    # a piece lying partly on a stack: its underside is the top of the highest ply it covers
    tall = _hand_scene([_square(0, 0, 20), _square(0, 0, 20), _square(10, -10, 20)])
    np.testing.assert_allclose([p.z_mm for p in tall.pieces], [0.0, t, 2 * t])
    from spectralgrasp.world.scenes import TextileScene

    swapped = [dataclasses.replace(p, instance_id=(1, 0, 2)[i]) for i, p in enumerate(scene.pieces)]
    with pytest.raises(FieldError, match="instance ids must be 0..n-1 in layer order"):
        TextileScene(swapped, scene.samples, scene.config, np.zeros((3, 3, 4)))


def test_a_folded_flap_shows_the_back_two_plies_up():
    front = [[0, 0], [20, 0], [20, 10], [10, 20], [0, 20]]  # the corner beyond x + y = 30 folded over
    flap = [[10, 10], [20, 10], [10, 20]]  # ... onto the piece (reflected over the fold line)
    scene = _hand_scene([front, _square(2, 2, 6), _square(11, 11, 3)], backs=[flap, None, None])
    t = scene.config.fabric_thickness_mm
    assert scene.pieces[2].z_mm == pytest.approx(2 * t)  # lying on the flap: the front ply and the flap
    pts = np.array([[5.0, 15.0], [10.5, 15.0], [18.0, 18.0], [4.0, 4.0]])  # front, flap, folded away, piece 1
    np.testing.assert_array_equal(scene.surface_index(pts[:, 0], pts[:, 1]), [0, 1, -1, 2])
    gt = scene.ground_truth(pts[:, 0], pts[:, 1])
    np.testing.assert_array_equal(np.diag(gt.back_side), [False, True, False, False])
    np.testing.assert_array_equal(np.diag(gt.instance_id), [0, 0, -1, 1])
    # piece 1 lies on the front of piece 0 (one ply), not on the flap
    assert scene.pieces[1].z_mm == pytest.approx(t)
    np.testing.assert_allclose(
        gt.full_area_mm2[0], 400 - 50, rtol=1e-2
    )  # the flap lies over the front (raster: the diagonal edge)


def test_labels_at_the_edges_of_the_raster():
    cfg = SceneConfig(area_mm=(-10.0, 10.0, -10.0, 10.0))
    scene = _hand_scene([_square(-15, -15, 30)], config=cfg)  # covers the whole area
    r = cfg.raster_mm
    v = np.array([-10 - r / 2, -10 + r / 2, 10 - r / 2, 10 + r / 2])  # outside, first cell, last cell, outside
    gt = scene.ground_truth(v, v)
    expect = np.array([-1, 0, 0, -1])
    np.testing.assert_array_equal(gt.instance_id, np.where((expect[:, None] >= 0) & (expect[None, :] >= 0), 0, -1))
    np.testing.assert_array_equal(scene.surface_index(v, v), [-1, 0, 0, -1])
    np.testing.assert_array_equal(scene.surface_index(v, np.zeros(4)), [-1, 0, 0, -1])


def test_reflectance_at_the_table_points_and_integer_coordinates():
    empty = make_scene(seed=0, n_pieces=0)
    table = materials.background_reflectance("table", WL)
    r = empty.reflectance_at(np.array([0.0, 50.0]), np.array([0.0, -80.0]), WL)
    np.testing.assert_allclose(r, np.broadcast_to(table, r.shape), rtol=1e-6)
    scene = make_scene(seed=4, fibres=("linen",), dyes=("yellow",), n_pieces=2)
    c = np.rint(scene.pieces[0].front_mm.mean(0)).astype(int)
    xi, yi = np.array([c[0], c[0] + 1]), np.array([c[1], c[1] - 1])
    np.testing.assert_array_equal(
        scene.reflectance_at(xi, yi, WL), scene.reflectance_at(xi.astype(float), yi.astype(float), WL)
    )
    with pytest.raises(FieldError, match=r"^reflectance_at: field 'y_mm': shape \(3,\) differs from x_mm \(2,\)"):
        scene.reflectance_at(np.zeros(2), np.zeros(3), WL)


def test_wrinkle_shading_follows_a_unit_light_direction():
    """Linen (no gloss): R = D t m with m = 1 + a slope, |slope| <= 1 along a unit light vector, so
    with the lamp on the opposite side (R+ - R-) / (R+ + R-) = a slope: nonzero, at most a."""
    a = SceneConfig().wrinkle_amplitude
    for az in (0.0, np.pi / 2):
        sides = [
            make_scene(
                seed=4,
                fibres=("linen",),
                dyes=("yellow",),
                n_pieces=1,
                config=SceneConfig(light_azimuth_rad=az + k * np.pi),
            )
            for k in (0, 1)
        ]
        p = sides[0].pieces[0]
        pts = p.front_mm.mean(0) + np.random.default_rng(0).uniform(-12, 12, (600, 2))
        pts = pts[MplPath(p.front_mm).contains_points(pts)]
        rp, rm = (s.reflectance_at(pts[:, 0], pts[:, 1], WL).astype(float) for s in sides)
        contrast = (rp - rm) / (rp + rm)
        assert np.abs(contrast).max() > 0.3 * a, az  # the light from this side shades the wrinkles
        assert np.abs(contrast).max() <= a + 1e-5, az


def test_surface_spectra_are_each_pieces_front_spectrum():
    scene = make_scene(
        seed=8, fibres=("linen", "silk"), dyes=("white", "yellow"), n_pieces=4, config=SceneConfig(fold_probability=1.0)
    )
    spectra = scene.surface_spectra(WL)
    assert spectra.shape == (4, WL.size) and spectra.dtype == np.float64
    for i, p in enumerate(scene.pieces):
        # the texture-free front: the material model's reflectance of that sample (its gloss
        # included), not its back's (less dye, matte)
        want = materials.reflectance(p.fibre, p.dye, WL, p.variation)
        np.testing.assert_allclose(spectra[i], want, atol=1e-6)
    assert any(p.fibre == "silk" for p in scene.pieces)


def test_polygon_area():
    from spectralgrasp.world.scenes import polygon_area

    tri = np.array([[1.0, 2.0], [5.0, 2.0], [1.0, 5.0]])  # legs 4 and 3
    assert polygon_area(tri) == pytest.approx(6.0)
    assert polygon_area(tri[::-1]) == pytest.approx(6.0)  # either orientation
    assert polygon_area(np.array(_square(3, -1, 2.5), dtype=float)) == pytest.approx(6.25)
    assert polygon_area(tri[:2]) == 0.0 and polygon_area(np.zeros((0, 2))) == 0.0


def test_scene_description_rebuilds_the_same_scene():
    """to_dict is 'everything needed to describe the scene': a scene rebuilt from its JSON alone has
    the same pieces, samples, labels and spectra."""
    import json

    from spectralgrasp.world.scenes import PhysicalSample, TextilePiece, TextileScene

    scene = make_scene(seed=9, layout="cluttered", n_pieces=6, config=SceneConfig(fold_probability=0.5))
    assert any(p.folded for p in scene.pieces) and not all(p.folded for p in scene.pieces)
    d = json.loads(json.dumps(scene.to_dict()))
    assert d["seed"] == 9 and d["layout"] == "cluttered"
    cfg = SceneConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["config"].items()})
    assert cfg == scene.config
    samples = {s["sample_id"]: PhysicalSample.from_dict(s) for s in d["samples"]}
    assert [s["sample_id"] for s in d["samples"]] == sorted(scene.samples)
    for sid, s in samples.items():
        want = scene.samples[sid]
        for f in dataclasses.fields(want):
            np.testing.assert_array_equal(getattr(s, f.name), getattr(want, f.name), err_msg=f.name)
    pieces = []
    for pd in d["pieces"]:
        kw = dict(pd, variation=materials.SampleVariation(**pd["variation"]))
        for k in ("footprint_mm", "front_mm", "back_mm"):
            kw[k] = np.asarray(pd[k], dtype=np.float64).reshape(-1, 2)
        kw["fold_line_mm"] = None if pd["fold_line_mm"] is None else np.asarray(pd["fold_line_mm"])
        pieces.append(TextilePiece(**kw))
    for got, want in zip(pieces, scene.pieces):
        for f in dataclasses.fields(want):
            np.testing.assert_array_equal(getattr(got, f.name), getattr(want, f.name), err_msg=f.name)
    again = TextileScene(pieces, samples, cfg, np.asarray(d["wrinkles"]), seed=d["seed"], layout=d["layout"])
    pts = np.random.default_rng(2).uniform(-140, 140, (3000, 2))
    np.testing.assert_array_equal(
        again.reflectance_at(pts[:, 0], pts[:, 1], WL), scene.reflectance_at(pts[:, 0], pts[:, 1], WL)
    )
    ga, gb = again.ground_truth(GRID.x_mm, GRID.y_mm), scene.ground_truth(GRID.x_mm, GRID.y_mm)
    for f in dataclasses.fields(gb):
        np.testing.assert_array_equal(getattr(ga, f.name), getattr(gb, f.name), err_msg=f.name)


def test_sample_pools_are_named_seeded_and_configured():
    pool = make_samples(7, ("silk", "wool"), ("black", "blue"), n_per_class=2)
    assert len(pool) == 8
    ids = [s.sample_id for s in pool]
    assert ids[:2] == [
        f"S{materials.material_id('silk', 'black'):02d}-000",
        f"S{materials.material_id('silk', 'black'):02d}-001",
    ]
    assert all(s.class_id == materials.material_id(s.fibre, s.dye) for s in pool)
    again = make_samples(7, ("silk", "wool"), ("black", "blue"), n_per_class=2)
    assert all(
        np.array_equal(a.outline_mm, b.outline_mm) and a.texture_seed == b.texture_seed for a, b in zip(pool, again)
    )
    gen = make_samples(np.random.default_rng(7), ("silk", "wool"), ("black", "blue"), n_per_class=2)
    assert all(np.array_equal(a.outline_mm, b.outline_mm) for a, b in zip(pool, gen))
    small = make_samples(7, ("silk",), ("black",), 3, config=SceneConfig(piece_size_mm=20.0), prefix="T")
    assert [s.sample_id[0] for s in small] == ["T"] * 3
    for s in small:
        assert 15 < np.ptp(s.outline_mm[:, 0]) < 25  # ~20 mm, not the default 50
    lo, hi = SceneConfig().weave_pitch_mm
    assert all(lo <= s.weave_pitch_mm <= hi for s in pool + small)


def test_polygon_distance_and_inside_tests():
    from spectralgrasp.world.scenes import points_in_polygon, polygon_distance

    sq = np.array(_square(0, 0, 1), dtype=float)
    far = np.array(_square(4, 0, 1), dtype=float)
    assert polygon_distance(sq, far) == pytest.approx(3.0)
    assert polygon_distance(far, sq) == pytest.approx(3.0)
    assert polygon_distance(sq, np.array(_square(2, 2, 1), dtype=float)) == pytest.approx(np.sqrt(2))
    tall = np.array([[1.5, -3.0], [2.5, -3.0], [2.5, 3.0], [1.5, 3.0]])  # nearest: a vertex to an edge
    assert polygon_distance(sq, tall) == pytest.approx(0.5)
    assert polygon_distance(tall, sq) == pytest.approx(0.5)
    assert polygon_distance(sq, np.array(_square(0.5, 0.5, 1), dtype=float)) == 0.0  # overlap
    assert polygon_distance(sq, np.array(_square(0.25, 0.25, 0.5), dtype=float)) == 0.0  # one inside the other
    assert polygon_distance(np.array(_square(0.25, 0.25, 0.5), dtype=float), sq) == 0.0
    # a plus sign: the bars cross, but no vertex of one lies inside the other
    h = np.array([[-3.0, -0.5], [3.0, -0.5], [3.0, 0.5], [-3.0, 0.5]])
    assert polygon_distance(h, h[:, ::-1].copy()) == 0.0
    assert polygon_distance(sq, sq[:2]) == np.inf
    # two thin triangles side by side, apart: no edge crosses (against fine samples of both boundaries)
    t1 = np.array([[-1.75, 0.52], [-0.9, 1.33], [-1.12, 0.17]])
    t2 = np.array([[-0.54, 0.14], [1.27, 0.32], [-1.69, -0.36]])
    sampled = cKDTree(_boundary_points(t1, 0.001)).query(_boundary_points(t2, 0.001))[0].min()
    assert polygon_distance(t1, t2) == pytest.approx(sampled, abs=2e-3) and sampled > 0.1
    # short edges (under 1 mm): the nearest point of an edge is found along it, not at its ends
    small = np.array(_square(0, 0, 0.5), dtype=float)
    dot = np.array([[0.25, 0.8], [0.3, 0.8], [0.25, 0.85]])
    assert polygon_distance(small, dot) == pytest.approx(0.3)
    # slanted edges: the crossing of the ray with an edge is interpolated along it
    wedge = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 2.0]])  # hypotenuse x = 4 - 2 y
    np.testing.assert_array_equal(
        points_in_polygon(np.array([[2.9, 0.5], [3.1, 0.5], [1.0, 1.4], [1.4, 1.4]]), wedge), [True, False, True, False]
    )
    assert polygon_distance(sq, np.array([[3.0, 0.0], [4.0, 0.0], [3.0, 1.0]])) == pytest.approx(2.0)  # a triangle
    # even-odd rule on a concave L, either orientation
    ell = np.array([[0, 0], [3, 0], [3, 1], [1, 1], [1, 3], [0, 3]], dtype=float)
    pts = np.array([[0.5, 0.5], [2.5, 0.5], [0.5, 2.5], [2.0, 2.0], [-0.5, 0.5], [3.5, 0.5], [0.5, 3.5]])
    want = [True, True, True, False, False, False, False]
    np.testing.assert_array_equal(points_in_polygon(pts, ell), want)
    np.testing.assert_array_equal(points_in_polygon(pts, ell[::-1]), want)


def test_a_fold_reflects_the_corner_over_the_fold_line():
    from spectralgrasp.world.scenes import _Fold, _fold_polygons, polygon_area

    sq = np.array(_square(-10, -10, 20), dtype=float)
    n = np.array([1.0, 1.0]) / np.sqrt(2)  # towards the corner (10, 10); the line x + y = 10
    front, back = _fold_polygons(sq, _Fold(np.array([5.0, 5.0]), n))
    assert polygon_area(front) == pytest.approx(350.0) and polygon_area(back) == pytest.approx(50.0)
    assert np.all((front - 5.0) @ n <= 1e-9) and np.all((back - 5.0) @ n <= 1e-9)  # both on the piece's side
    assert {tuple(np.round(p, 9) + 0.0) for p in back} == {(10.0, 0.0), (0.0, 0.0), (0.0, 10.0)}
    signed = lambda p: 0.5 * float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))  # noqa: E731
    assert signed(front) > 0 and signed(back) > 0  # counter-clockwise, like the outline
    same, none = _fold_polygons(sq, None)
    assert same is sq and none.shape == (0, 2)


def test_generated_folds_cut_a_corner_of_the_planned_depth():
    cfg = SceneConfig(fold_probability=1.0)
    scene = make_scene(seed=21, layout="cluttered", n_pieces=10, config=cfg)
    from spectralgrasp.world.scenes import polygon_area

    lo, hi = cfg.fold_depth_frac
    for p in scene.pieces:
        assert p.folded and p.fold_line_mm is not None
        side = np.sqrt(polygon_area(p.footprint_mm))
        share = polygon_area(p.back_mm) / side**2
        # a cut at depth d along the diagonal of a square corner has area ~d^2 (tilted: a little more)
        assert 0.8 * lo**2 < share < 1.3 * hi**2, share
        # the fold line (20 mm long) is the mirror between the flap and the corner it came from
        a, b = p.fold_line_mm
        assert np.hypot(*(b - a)) == pytest.approx(20.0)
        t = (b - a) / 20.0
        nrm = np.array([-t[1], t[0]])
        mirrored = p.back_mm - 2.0 * ((p.back_mm - a) @ nrm)[:, None] * nrm[None, :]
        assert _inside_any([p.footprint_mm], mirrored.mean(0, keepdims=True)).all()
        assert not _inside_any([p.front_mm], mirrored.mean(0, keepdims=True)).any()
    # the fold draw does not depend on the probability: fewer folds are a subset of more folds
    folded = [
        {
            p.sample_id
            for p in make_scene(seed=22, layout="cluttered", n_pieces=10, config=SceneConfig(fold_probability=q)).pieces
            if p.folded
        }
        for q in (0.3, 0.7)
    ]
    assert folded[0] < folded[1]


def test_outline_is_a_square_of_the_configured_size_traced_counter_clockwise():
    from spectralgrasp.world.scenes import make_outline, polygon_area

    exact = SceneConfig(
        size_jitter_frac=0.0, aspect_jitter_frac=0.0, edge_jitter_mm=0.0, piece_size_mm=40.0, edge_points_per_side=5
    )
    p = make_outline(np.random.default_rng(0), exact)
    assert p.shape == (20, 2)
    np.testing.assert_allclose(p[::5], [[-20, -20], [20, -20], [20, 20], [-20, 20]])  # corners at k * side
    np.testing.assert_allclose(p[:6, 0], [-20, -12, -4, 4, 12, 20])  # evenly along the first side
    assert polygon_area(p) == pytest.approx(1600.0)
    assert float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1))) > 0
    rough = make_outline(
        np.random.default_rng(1),
        SceneConfig(size_jitter_frac=0.0, aspect_jitter_frac=0.0, edge_jitter_mm=1.0, piece_size_mm=40.0),
    )
    dev = np.abs(np.abs(rough) - 20.0).min(axis=1)  # distance from the ideal square's nearest side line
    assert 0.2 < dev.max() < 4.0 and dev.mean() < 1.5
    # every side wanders by about edge_jitter_mm along its own normal (not twice that, not along the side)
    fine = make_outline(
        np.random.default_rng(2),
        SceneConfig(
            size_jitter_frac=0.0,
            aspect_jitter_frac=0.0,
            edge_jitter_mm=1.0,
            piece_size_mm=40.0,
            edge_points_per_side=60,
        ),
    )
    devs = []
    for k, (axis, sign) in enumerate([(1, -1), (0, 1), (1, 1), (0, -1)]):
        side = fine[60 * k + 1 : 60 * (k + 1)]  # without the corner
        assert 0.6 < np.std(side[:, axis] - sign * 20.0) < 1.5, k
        devs.append(side[:, axis] - sign * 20.0)
    # smoothed (a 3-tap average): neighbouring points wander together (correlation 2/3), no zig-zag
    pairs = np.concatenate([np.stack([d[:-1], d[1:]]) for d in devs], axis=1)
    assert np.corrcoef(pairs)[0, 1] > 0.45
    # aspect jitter changes the shape, not the area: w h = size^2
    for seed in range(5):
        a = make_outline(
            np.random.default_rng(seed),
            SceneConfig(size_jitter_frac=0.0, aspect_jitter_frac=0.2, edge_jitter_mm=0.0, piece_size_mm=40.0),
        )
        assert polygon_area(a) == pytest.approx(1600.0)


def test_scene_config_refuses_each_bad_field():
    for kw, field in [
        ({"area_mm": (10.0, 0.0, 0.0, 10.0)}, "area_mm"),
        ({"area_mm": (0.0, 10.0, 5.0, 5.0)}, "area_mm"),
        ({"raster_mm": 0.0}, "raster_mm"),
        ({"piece_size_mm": -1.0}, "piece_size_mm"),
        ({"fabric_thickness_mm": 0.0}, "fabric_thickness_mm"),
        ({"fold_probability": 1.5}, "fold_probability"),
        ({"fold_probability": -0.1}, "fold_probability"),
        ({"edge_points_per_side": 0}, "edge_points_per_side"),
    ]:
        with pytest.raises(FieldError, match=rf"^SceneConfig: field '{field}'"):
            SceneConfig(**kw)
    SceneConfig(fold_probability=0.0, min_gap_mm=0.0, edge_points_per_side=1)  # the bounds themselves are fine
    SceneConfig(fold_probability=1.0)


def test_generated_pieces_lie_in_the_area_at_their_pose_with_balanced_classes():
    # (its own scenes, not the module fixtures: mutmut maps a module fixture's calls to the first
    # test that uses it, so checks on a fixture's scene would not run against the generator's mutants)
    from spectralgrasp.world.scenes import PAPER_FIBRES

    yaws = []
    for layout, n, seed in (("discrete", 16, 11), ("cluttered", 20, 12)):
        scene = make_scene(seed=seed, layout=layout)
        assert len(scene.pieces) == n and scene.layout == layout and scene.seed == seed
        x0, x1, y0, y1 = scene.config.area_mm
        classes = []
        for i, p in enumerate(scene.pieces):
            assert p.instance_id == i and p.layer == i and p.sample_id == f"seed{seed}-{i:03d}"
            assert p.fibre in PAPER_FIBRES and p.dye in materials.DYES
            assert p.class_id == materials.material_id(p.fibre, p.dye) == scene.samples[p.sample_id].class_id
            assert 0.0 <= p.yaw_rad < 2 * np.pi
            yaws.append(p.yaw_rad)
            for q in _piece_polys(p):
                assert q[:, 0].min() >= x0 and q[:, 0].max() <= x1 and q[:, 1].min() >= y0 and q[:, 1].max() <= y1
            # the footprint is the sample's outline turned by yaw about, and moved to, the pose
            c, s = np.cos(p.yaw_rad), np.sin(p.yaw_rad)
            want = scene.samples[p.sample_id].outline_mm @ np.array([[c, s], [-s, c]]) + (p.x_mm, p.y_mm)
            np.testing.assert_allclose(p.footprint_mm, want, atol=1e-9)
            classes.append(p.class_id)
        counts = np.bincount(classes, minlength=max(classes) + 1)[np.unique(classes)]
        assert len(np.unique(classes)) == 16 and counts.max() - counts.min() <= 1  # every class once per round
    assert max(yaws) > 5.0 and min(yaws) < 1.0  # any orientation


def test_cluttered_pieces_gather_in_piles_and_stack_where_told():
    cfg = SceneConfig(cluster_count=(1, 1), cluster_sigma_mm=10.0, stack_probability=0.0, fold_probability=0.0)
    scene = make_scene(seed=41, layout="cluttered", n_pieces=10, config=cfg)
    xy = np.array([(p.x_mm, p.y_mm) for p in scene.pieces])
    assert np.hypot(*(xy - xy.mean(0)).T).max() < 45.0  # one pile of sigma 10 mm
    spread = make_scene(
        seed=41,
        layout="cluttered",
        n_pieces=10,
        config=SceneConfig(cluster_count=(4, 4), cluster_sigma_mm=10.0, stack_probability=0.0),
    )
    xy4 = np.array([(p.x_mm, p.y_mm) for p in spread.pieces])
    assert np.hypot(*(xy4 - xy4.mean(0)).T).max() > 45.0  # four piles spread over the table
    for seed in range(12):  # pile centres lie a piece size inside the area, so the pile fits in it
        one = make_scene(
            seed=seed,
            layout="cluttered",
            n_pieces=3,
            config=SceneConfig(
                area_mm=(-100.0, 100.0, -100.0, 100.0),
                cluster_count=(1, 1),
                cluster_sigma_mm=3.0,
                stack_probability=0.0,
            ),
        )
        c = np.array([(p.x_mm, p.y_mm) for p in one.pieces]).mean(0)
        assert np.all(np.abs(c) <= 50.0 + 6.0), c
    stacked = make_scene(
        seed=42,
        layout="cluttered",
        n_pieces=10,
        config=SceneConfig(stack_probability=1.0, stack_offset_mm=2.0, cluster_sigma_mm=80.0),
    )
    xy = np.array([(p.x_mm, p.y_mm) for p in stacked.pieces])
    for k in range(1, len(xy)):  # each dropped onto an earlier piece, within a few offsets of its centre
        assert np.hypot(*(xy[:k] - xy[k]).T).min() < 10.0
    assert stacked.ground_truth(GRID.x_mm, GRID.y_mm).layer_count.max() >= 5


def test_a_flap_shows_the_back_spectrum_with_the_fronts_texture():
    """The front and back of a piece share its texture; only the back's spectrum differs (less dye).
    With back factors of 1 the flap looks exactly like the front would there."""
    front = [[0, 0], [20, 0], [20, 10], [10, 20], [0, 20]]
    flap = [[10, 10], [20, 10], [10, 20]]
    pts = np.array([[12.0, 12.0], [13.0, 11.5], [11.5, 14.0]])  # on the flap
    other = _square(-35, -35, 10)  # a second piece elsewhere: each surface must keep its own piece's texture
    plain = _hand_scene([_square(0, 0, 20), other])
    same = _hand_scene(
        [front, other],
        backs=[flap, None],
        config=SceneConfig(area_mm=(-40.0, 40.0, -40.0, 40.0), back_dye_load_factor=1.0, back_gloss_factor=1.0),
    )
    dyed = _hand_scene([front, other], backs=[flap, None])
    r0, r1, r2 = (s.reflectance_at(pts[:, 0], pts[:, 1], WL).astype(float) for s in (plain, same, dyed))
    np.testing.assert_allclose(r1, r0, rtol=1e-6)
    v = materials.SampleVariation()
    ratio = materials.reflectance("linen", "blue", WL, dataclasses.replace(v, dye_load=0.85)) / materials.reflectance(
        "linen", "blue", WL, v
    )
    np.testing.assert_allclose(r2 / r0, np.broadcast_to(ratio, r0.shape), rtol=1e-5)
    assert np.mean(ratio) > 1.0  # less dye: lighter


def test_the_texture_moves_and_turns_with_the_piece():
    base = np.array(_square(-10, -10, 20), dtype=float)
    yaw = np.pi / 2
    rot = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    moved = base @ rot + (7.0, -4.0)
    a = _hand_scene([base])
    b = _hand_scene([moved], yaws=[yaw])
    pts = np.random.default_rng(3).uniform(-8, 8, (200, 2))
    ra = a.reflectance_at(pts[:, 0], pts[:, 1], WL)
    q = pts @ rot + (7.0, -4.0)
    rb = b.reflectance_at(q[:, 0], q[:, 1], WL)
    np.testing.assert_allclose(rb, ra, rtol=1e-5)
    assert ra[:, 0].std() > 0.01 * ra[:, 0].mean()  # there is a texture to move


def test_wrinkles_are_drawn_in_the_configured_wavelength_range():
    cfg = SceneConfig(wrinkle_wavelength_mm=(12.0, 20.0))
    w = np.asarray(make_scene(seed=5, n_pieces=6, config=cfg).to_dict()["wrinkles"])
    assert w.shape == (6, 3, 4)
    k = np.hypot(w[..., 0], w[..., 1])
    assert np.all((k >= 2 * np.pi / 20.0 - 1e-12) & (k <= 2 * np.pi / 12.0 + 1e-12))
    assert np.all((w[..., 2] >= 0) & (w[..., 2] < 2 * np.pi)) and np.all((w[..., 3] >= 0.5) & (w[..., 3] <= 1.0))
    assert np.ptp(np.arctan2(w[..., 1], w[..., 0])) > 1.0  # directions spread
    assert np.all(np.ptp(w[..., 3], axis=1) > 0)  # each wave its own weight


def test_errors_name_the_field_the_problem_and_the_fix():
    cases = [
        (
            lambda: make_scene(layout="heap"),
            r"^make_scene: field 'layout': unknown layout 'heap' \(fix: choose one of \['discrete', 'cluttered'\]\)$",
        ),
        (lambda: make_scene(dyes=("mauve",)), r"^make_scene: field 'dyes': unknown dye 'mauve' \(fix: choose from \["),
        (
            lambda: make_scene(fibres=("kevlar",)),
            r"^make_scene: field 'fibres': unknown fibre 'kevlar' \(fix: choose from \[",
        ),
        (lambda: make_scene(n_pieces=-1), r"^make_scene: field 'n_pieces': must be >= 0, got -1$"),
        (
            lambda: make_scene(seed=0).ground_truth(np.zeros((2, 2)), np.zeros(3)),
            r"^ground_truth: field 'x_mm/y_mm': expected 1-D grid axes, got \(2, 2\) and \(3,\) \(fix: pass the cube's x_mm",
        ),
        (
            lambda: SceneConfig(area_mm=(10.0, 0.0, 0.0, 10.0)),
            r"^SceneConfig: field 'area_mm': empty area \(10.0, 0.0, 0.0, 10.0\) \(fix: give \(x0, x1, y0, y1\)",
        ),
        (lambda: SceneConfig(raster_mm=0.0), r"^SceneConfig: field 'raster_mm': must be > 0, got 0.0$"),
        (lambda: SceneConfig(min_gap_mm=-1.0), r"^SceneConfig: field 'min_gap_mm': must be >= 0, got -1.0$"),
        (lambda: SceneConfig(fold_probability=2.0), r"^SceneConfig: field 'fold_probability': must be in \[0, 1\]$"),
        (lambda: SceneConfig(edge_points_per_side=0), r"^SceneConfig: field 'edge_points_per_side': must be >= 1$"),
    ]
    for make, pattern in cases:
        with pytest.raises(FieldError, match=pattern):
            make()
    # a piece that cannot be placed is named, with what to change
    tight = SceneConfig(area_mm=(-40.0, 40.0, -40.0, 40.0), placement_restarts=0, max_placement_attempts=50)
    with pytest.raises(
        FieldError,
        match=r"^make_scene: field 'n_pieces': could not place piece 2 of 2 \(discrete.*"
        r"\(fix: use fewer pieces, a smaller min_gap_mm or a larger area_mm\)$",
    ):
        make_scene(seed=0, n_pieces=2, config=tight)


def test_free_space_candidates_keep_their_clearance():
    from spectralgrasp.world.scenes import _FreeSpace

    free = _FreeSpace((-50.0, 50.0, -30.0, 30.0))
    block = np.array(_square(-10, -10, 20), dtype=float)
    free.occupy([block + (20.0, 0.0)])  # 10..30 x -10..10
    assert free.occ[20, 70] and free.occ[39, 79] and not free.occ[20, 50] and not free.occ[5, 70]
    rng = np.random.default_rng(0)
    pts = np.array([free.candidate(rng, 12.0) for _ in range(300)])
    from spectralgrasp.world.scenes import _point_segment_distance, points_in_polygon

    shifted = block + (20.0, 0.0)
    assert not points_in_polygon(pts, shifted).any()
    assert _point_segment_distance(pts, shifted).min() >= 12.0 - 1.5  # a 1 mm map
    assert np.all(
        (pts[:, 0] >= -50 + 10.5) & (pts[:, 0] <= 50 - 10.5) & (pts[:, 1] >= -30 + 10.5) & (pts[:, 1] <= 30 - 10.5)
    )
    assert np.ptp(pts[:, 0]) > 40 and np.ptp(pts[:, 1]) > 3  # all the free room, not one spot
    assert free.candidate(rng, 40.0) is None  # nowhere 40 mm from everything


def test_hand_scene_types_default_layout_and_pieces_off_the_grid():
    from spectralgrasp.world.scenes import TextileScene

    scene = _hand_scene([_square(0, 0, 20), _square(10, 10, 20), _square(-35, -35, 5)])  # the top one far away
    xs = np.linspace(2.0, 28.0, 14)  # a grid that misses the top piece
    gt = scene.ground_truth(xs, xs)
    assert gt.class_id.dtype == np.int16 and gt.instance_id.dtype == np.int16 and gt.instance_stack.dtype == np.int16
    assert gt.layer_count.dtype == np.int8 and gt.back_side.dtype == bool and gt.instance_class.dtype == np.int16
    both = (xs[None, :] > 10) & (xs[None, :] < 20) & (xs[:, None] > 10) & (xs[:, None] < 20)
    assert both.any()
    np.testing.assert_array_equal(gt.instance_stack[both][:, :2], np.broadcast_to([1, 0], (both.sum(), 2)))
    np.testing.assert_array_equal(gt.layer_count[both], 2)
    plain = TextileScene(scene.pieces, scene.samples, scene.config, np.zeros((3, 3, 4)))
    assert plain.layout == "discrete" and plain.seed is None
    swapped = [dataclasses.replace(p, instance_id=(1, 0, 2)[i]) for i, p in enumerate(scene.pieces)]
    with pytest.raises(FieldError, match=r"^TextileScene: field 'pieces': instance ids must be"):
        TextileScene(swapped, scene.samples, scene.config, np.zeros((3, 3, 4)))


def test_the_weave_texture_stays_within_the_fibres_contrast():
    scene = _hand_scene([_square(-10, -10, 20)])  # linen, no wrinkles, no gloss: R = D t
    wc = materials.weave_contrast("linen")
    pts = np.random.default_rng(5).uniform(-9.5, 9.5, (6000, 2))
    r = scene.reflectance_at(pts[:, 0], pts[:, 1], WL).astype(float)
    t = r / scene.surface_spectra(WL)[0]
    np.testing.assert_allclose(t, t[:, :1] * np.ones_like(t), rtol=1e-5)  # one factor for all wavelengths
    assert t.min() >= 1 - wc - 1e-5 and t.max() <= 1 + wc + 1e-5
    assert np.ptp(t) > wc  # and the texture uses most of it


def test_every_surface_of_a_folded_scene_is_shaded():
    scene = make_scene(seed=3, config=SceneConfig(fold_probability=1.0), fibres=("linen",), dyes=("blue",), n_pieces=4)
    gt = scene.ground_truth(GRID.x_mm, GRID.y_mm)
    X, Y = np.meshgrid(GRID.x_mm, GRID.y_mm)
    on = gt.instance_id >= 0
    r = scene.reflectance_at(X[on], Y[on], WL)
    assert np.isfinite(r).all() and (r > 0).all() and (r < 1.2).all()
    # the flap of every piece (the last one included) has its own piece's texture, not a neighbour's
    back = gt.back_side[on]
    assert set(gt.instance_id[on][back]) == set(range(4))


def test_spectra_follow_the_wavelengths_asked_for():
    scene = make_scene(seed=8, fibres=("linen", "wool"), dyes=("yellow",), n_pieces=2)
    other = np.linspace(450.0, 950.0, WL.size)  # same count, other wavelengths
    a = scene.surface_spectra(WL)
    b = scene.surface_spectra(other)
    for i, p in enumerate(scene.pieces):
        np.testing.assert_allclose(b[i], materials.reflectance(p.fibre, p.dye, other, p.variation), atol=1e-6)
    np.testing.assert_array_equal(scene.surface_spectra(WL), a)


def test_gloss_is_a_flat_term_of_the_soiled_glossy_surface():
    """A silk piece without wrinkles: R = (S - g) t + g with S its front spectrum and g its gloss
    (default gloss x scale, soiled share removed): R is affine in S with slope t and intercept
    g (1 - t), whatever the point."""
    v = materials.SampleVariation(soiling=0.25)
    scene = _hand_scene([_square(-10, -10, 20)], fibre="silk", dye="yellow", variation=v)
    s = scene.surface_spectra(WL)[0]
    pts = np.random.default_rng(1).uniform(-9, 9, (400, 2))
    r = scene.reflectance_at(pts[:, 0], pts[:, 1], WL).astype(float)
    slope, icpt = np.polyfit(s, r.T, 1)
    ok = np.abs(1 - slope) > 0.02
    assert ok.sum() > 50
    g = icpt[ok] / (1 - slope[ok])
    np.testing.assert_allclose(g, materials.default_gloss("silk") * (1 - 0.25), rtol=0.02)


def test_the_gap_check_looks_at_corners_not_only_at_circles():
    from spectralgrasp.world.scenes import _clear_of

    sq = np.array(_square(-10, -10, 20), dtype=float)  # circumradius 14.14 mm
    r = float(np.hypot(10, 10))
    d = 2 * r + 5.0  # along the diagonal: the facing corners are 5 mm apart
    other = sq + d / np.sqrt(2)
    centre = (d / np.sqrt(2), d / np.sqrt(2))
    assert not _clear_of([other], centre, r, [(0.0, 0.0, 0.0)], [[sq]], [r], 10.0)  # 5 mm < a 10 mm gap
    assert _clear_of([other], centre, r, [(0.0, 0.0, 0.0)], [[sq]], [r], 4.0)
