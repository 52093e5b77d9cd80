"""edmd: event-driven molecular dynamics of dissipative hard spheres (tapsuite's engine)."""
from ._layout import check_packages

check_packages()  # analysis and validation are this installation's, before edmd imports them

from ._core import CollapseError  # noqa: E402
from .restitution import Restitution  # noqa: E402
from .settling import SleepRule  # noqa: E402
from .simulation import Simulation  # noqa: E402

__version__ = "0.1.0"
__all__ = ["Simulation", "Restitution", "SleepRule", "CollapseError", "__version__"]
