"""What the simulated cameras image: anything that answers "reflectance at (x_mm, y_mm)"."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Scene(Protocol):
    """A planar scene on the table (table frame, mm; see cube.geometry).

    `reflectance_at` returns float32 (n_points, n_wavelengths) for 1-D arrays of points;
    points outside the scene's own extent return its background. Scenes may cache their
    spectra per wavelength grid, so calling with the same `wavelength_nm` array is cheap.
    """

    def reflectance_at(self, x_mm: np.ndarray, y_mm: np.ndarray, wavelength_nm: np.ndarray) -> np.ndarray: ...
