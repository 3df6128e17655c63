"""Fixed vector layouts of the firmware's inputs and outputs (the tick works on arrays only).

The process wrapper converts ICD messages to and from these arrays outside the tick, so the tick
itself allocates nothing. Units are SI with angles in rad; plane angles positive = dive.
"""

from __future__ import annotations

SENSOR_FIELDS = ("depth", "depth_rate", "pitch", "pitch_rate", "roll", "roll_rate", "heading",
                 "yaw_rate", "speed", "shaft_rpm")
"""Sensor vector: names as in ``sensor_limits.toml`` (depth m, depth_rate m/s, pitch rad, ...)."""

FEEDBACK_FIELDS = ("stern_plane", "sail_plane", "rudder")
"""Actuator position feedback (rad), checked against the commands for jams."""

COMMAND_FIELDS = ("stern_plane_cmd_rad", "sail_plane_cmd_rad", "rudder_cmd_rad", "rpm_cmd",
                  "blow_fwd", "blow_aft", "vent_fwd", "vent_aft")
"""Actuator command vector written by every tick."""

ORDER_FIELDS = ("depth_m", "speed_kn", "heading_deg", "pitch_deg")
"""Operator orders (NaN = no order on that axis)."""

# Mode of the firmware (ActuatorFrame.mode).
MODE_NORMAL = 0
MODE_FAILSAFE = 1
MODE_JAM_RECOVERY = 2
MODE_FLOOD_RECOVERY = 3

# Failsafe flag bits (ActuatorFrame.failsafe and the status counters).
FS_SENSOR_INVALID = 1
FS_SENSOR_STALE = 2
FS_ACTUATOR_DISAGREE = 4
FS_NO_ORDERS = 8
FS_INTERNAL = 16

FAILSAFE_NAMES = {FS_SENSOR_INVALID: "sensor_invalid", FS_SENSOR_STALE: "sensor_stale",
                  FS_ACTUATOR_DISAGREE: "actuator_disagree", FS_NO_ORDERS: "no_orders",
                  FS_INTERNAL: "internal_error"}
