"""The cell layout takes its field of view and pick area from their owners."""

from spectralgrasp.cell.layout import CellLayout


def test_the_field_of_view_is_the_corrected_grid_and_the_pick_area_the_scenes():
    from spectralgrasp.cell.layout import FIELD_OF_VIEW_MM
    from spectralgrasp.cube.geometry import ExactModel, PrismGeometry, default_grid
    from spectralgrasp.world.scenes import SceneConfig

    grid = default_grid(ExactModel(PrismGeometry()))
    x0, x1, y0, y1 = FIELD_OF_VIEW_MM
    # the grid's extent to within a millimetre
    assert abs(grid.x_mm.min() - x0) < 1 and abs(x1 - grid.x_mm.max()) < 1
    assert abs(grid.y_mm.min() - y0) < 1 and abs(y1 - grid.y_mm.max()) < 1
    assert CellLayout().pick_area_mm == SceneConfig().area_mm
