from .acquisition import AcquisitionConfig, acquire_scan
from .camera_aravis import AravisLineCamera
from .config import HardwareConfig, load_config, parse_config
from .cup import CUP_DIAMETER_MM
from .protocols import EncoderSample, Frame, LineCamera, ScanServo, ScanStage, SuctionCup
from .robot import Robot, RobotAction, RobotObservation
from .robot_tcp import TcpRobot
from .servo_tcp import TcpScanServo
from .sim_prism import SimulatedPrism, scan_references, simulate_scan
from .sim_suction import SimulatedSuctionCup
from .suction_modbus import ModbusSuctionCup, parse_modbus_url

__all__ = [
    "AcquisitionConfig",
    "AravisLineCamera",
    "CUP_DIAMETER_MM",
    "EncoderSample",
    "Frame",
    "HardwareConfig",
    "LineCamera",
    "ModbusSuctionCup",
    "Robot",
    "RobotAction",
    "RobotObservation",
    "ScanServo",
    "ScanStage",
    "SimulatedPrism",
    "SimulatedSuctionCup",
    "SuctionCup",
    "TcpRobot",
    "TcpScanServo",
    "acquire_scan",
    "load_config",
    "parse_config",
    "parse_modbus_url",
    "scan_references",
    "simulate_scan",
]
