"""Drive simulator: two-track vehicle with Pacejka tyres and wheel dynamics, ESC-grade sensors,
reference-bus CAN log and truth file. Never imports the filters or their models (docs/DESIGN.md)."""

from .manoeuvres import MANOEUVRES
from .simulate import SimResult, simulate

__all__ = ["MANOEUVRES", "SimResult", "simulate"]
