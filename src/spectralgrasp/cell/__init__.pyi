from .arm_executor import ArmExecutor
from .cup import CupParams
from .layout import CellLayout, fibre_bins
from .loop import LoopConfig, ScanFeed, SortingResult, run_sorting
from .oracle import OraclePerceiver
from .pick import KinematicToolExecutor, PickSettings
from .replay import replay
from .safety import GuardedCell, Safety, SafetyLimits
from .sensors import HsiScanner, PerceptionPerceiver, RgbScanner
from .sim_cell import SimCell, SimSuctionCup
from .sim_robot import SimRobot, arm_cell

__all__ = [
    "ArmExecutor",
    "CellLayout",
    "CupParams",
    "GuardedCell",
    "HsiScanner",
    "KinematicToolExecutor",
    "LoopConfig",
    "OraclePerceiver",
    "PerceptionPerceiver",
    "PickSettings",
    "RgbScanner",
    "Safety",
    "SafetyLimits",
    "ScanFeed",
    "SimCell",
    "SimRobot",
    "SimSuctionCup",
    "SortingResult",
    "arm_cell",
    "fibre_bins",
    "replay",
    "run_sorting",
]
