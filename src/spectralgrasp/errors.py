"""Typed errors. Each names the offending field (or device) and says how to fix it.

Bad input must never turn into silent zeros: the reconstruction, the file readers and
the device drivers raise one of these instead.
"""

from __future__ import annotations


class SpectralGraspError(Exception):
    """Base class for every error this package raises on purpose."""


class FieldError(SpectralGraspError, ValueError):
    """A named field of a file or a data structure is missing or malformed."""

    def __init__(self, source: str, field: str, problem: str, fix: str = ""):
        self.source = source
        self.field = field
        self.problem = problem
        self.fix = fix
        msg = f"{source}: field '{field}': {problem}"
        if fix:
            msg += f" (fix: {fix})"
        super().__init__(msg)


class ScanFormatError(FieldError):
    """A raw scan file (frames + angles + references) is malformed."""


class CubeFormatError(FieldError):
    """A corrected-cube file is malformed."""


class RecordFormatError(FieldError):
    """A run record cannot be read (not MCAP, or not a spectralgrasp run)."""


class CalibrationError(SpectralGraspError):
    """A geometric or radiometric calibration could not be computed or loaded."""


class StreamError(SpectralGraspError, ValueError):
    """Frames and encoder angles do not form a usable sweep (too few, all outside the facet...)."""


class DeviceError(SpectralGraspError):
    """A device failed (not connected, bad reply)."""

    def __init__(self, device: str, problem: str, fix: str = ""):
        self.device = device
        msg = f"{device}: {problem}"
        if fix:
            msg += f" (fix: {fix})"
        super().__init__(msg)


class DeviceTimeout(DeviceError, TimeoutError):
    """A device did not answer in time."""


class EStopError(DeviceError):
    """The software e-stop is engaged: the controller refuses set-points."""


class WorkspaceError(DeviceError):
    """A set-point would take the tool outside the workspace limits."""


class DroppedPieceError(DeviceError):
    """The cup lost its piece before the release."""


class MotionError(SpectralGraspError, ValueError):
    """A motion could not be planned (bad waypoints, a limit that cannot be met)."""


class UnreachableError(MotionError):
    """A waypoint (or a sample between waypoints) has no joint solution for a downward tool."""

    def __init__(self, what: str, xyz_mm, reason: str, index: int | None = None):
        self.what = what
        self.index = index
        self.xyz_mm = tuple(float(v) for v in xyz_mm)
        self.reason = reason
        xyz = ", ".join(f"{v:.1f}" for v in self.xyz_mm)
        super().__init__(
            f"{what} [{xyz}] mm is unreachable: {reason} (fix: move it into the arm's workspace, see docs/motion.md)"
        )


class ClusterError(SpectralGraspError):
    """A distributed run failed: no cluster at the address, a task that failed after its retries,
    or results a node wrote where the driver cannot see them."""

    def __init__(self, where: str, problem: str, fix: str = ""):
        self.where = where
        self.problem = problem
        self.fix = fix
        msg = f"{where}: {problem}"
        if fix:
            msg += f" (fix: {fix})"
        super().__init__(msg)
