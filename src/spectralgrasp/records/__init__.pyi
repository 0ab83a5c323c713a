from .reader import RunLog, read_record
from .schemas import FORMAT
from .writer import RunRecorder

__all__ = [
    "FORMAT",
    "RunLog",
    "RunRecorder",
    "read_record",
]
