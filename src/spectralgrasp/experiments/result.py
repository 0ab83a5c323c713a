"""What an experiment run returns: `ExperimentResult`, its figures and where they were written.

Every `experiments.<name>.run` returns one. Its figures are the JSON document the run wrote (the same
keys as the file: `summary` first among them where the experiment has one), so it reads like the
mapping it replaced (`result["summary"]`) and `to_json()` gives the document back.

>>> r = ExperimentResult("geometry", {"summary": {"rms_error_px": 0.19}, "quick": True})
>>> r.summary["rms_error_px"], r["quick"], r.to_json() == {"summary": {"rms_error_px": 0.19}, "quick": True}
(0.19, True, True)
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True, eq=False)  # equality is the Mapping's: a result equals the dict it holds
class ExperimentResult(Mapping[str, Any]):
    experiment: str  # the `spectralgrasp experiment` name, e.g. "sorting"
    figures: Mapping[str, Any]  # the JSON document of the run
    json_path: Path | None = None  # where it was written (None: not written)

    @property
    def summary(self) -> Mapping[str, Any]:
        """The headline figures (the whole document where the experiment has no summary)."""
        s = self.figures.get("summary")
        return s if isinstance(s, Mapping) else self.figures

    def to_json(self) -> dict[str, Any]:
        return dict(self.figures)

    def __getitem__(self, key: str) -> Any:
        return self.figures[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.figures)

    def __len__(self) -> int:
        return len(self.figures)


__all__ = ["ExperimentResult"]
