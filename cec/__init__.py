"""cec: receding-horizon certainty-equivalent control (NMPC on the error dynamics) with CasADi."""

from .controller import CECController
from .settings import CECSettings

__all__ = ["CECController", "CECSettings"]
