"""Interface control document shared by firmware, plant and GCS: typed messages and codecs.

- :mod:`hil.icd.messages` — typed messages (units in field names) and flag enums;
- ``subeps.xml`` + :mod:`hil.icd.mavlink_codec` / :mod:`hil.icd.mavlink_wire` — MAVLink 2;
- ``subeps.dbc`` + :mod:`hil.icd.can_codec` — classic CAN.

Neither side imports the other's code: both import only this package.
"""

from subeps.hil.icd.messages import *  # noqa: F403
from subeps.hil.icd.messages import __all__ as _messages_all

__all__ = list(_messages_all)
