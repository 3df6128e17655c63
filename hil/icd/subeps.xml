<?xml version="1.0"?>
<!--
  subeps MAVLink 2 dialect: the part of the interface control document that common.xml lacks.

  Standard messages carry everything they can (see hil/icd/mavlink_codec.py for the field maps):
    plant -> firmware   HIL_STATE_QUATERNION (attitude, body rates, alt = -depth [mm],
                        NED velocity, true_airspeed = |V| through water) + SUBEPS_HIL_PLANT
                        (same time_usec: lockstep seq, validity, body velocity, actuator
                        positions, shaft, ballast, flooding)
    firmware -> plant   HIL_ACTUATOR_CONTROLS: controls[0..7] = stern plane, sail plane,
                        rudder [rad], rpm [rpm], blow fwd, blow aft, vent fwd, vent aft [0..1]
                        (physical units, not -1..1); time_usec echoes the sensor frame;
                        flags bit 0 = HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP, and the bits common.xml
                        leaves unassigned carry: bits 8..15 SUBEPS_CONTROL_MODE,
                        bits 16..23 SUBEPS_FAILSAFE, bits 32..63 lockstep seq.
    firmware -> GCS     HEARTBEAT (MAV_TYPE_SUBMARINE, custom_mode = SUBEPS_CONTROL_MODE),
                        ATTITUDE + VFR_HUD (alt = -depth, climb = -depth rate, airspeed = speed
                        through water), STATUSTEXT, COMMAND_ACK, SUBEPS_EPS_STATUS (its
                        extension fields: the SOE table's id, boundary and samples),
                        SUBEPS_BALLAST_STATUS
    GCS -> firmware     COMMAND_LONG MAV_CMD_SUBEPS_SET_ORDER; MAV_CMD_DO_CHANGE_SPEED,
                        MAV_CMD_CONDITION_YAW and MAV_CMD_DO_CHANGE_ALTITUDE are accepted too.

  Message ids 53000..53009 and MAV_CMD 53000..53009 are unused by every dialect pymavlink ships.
  Regenerate the Python module with: python -m hil.icd.build_dialect
-->
<mavlink>
  <include>common.xml</include>
  <enums>
    <enum name="SUBEPS_SENSOR_VALID" bitmask="true">
      <description>Validity of SensorFrame measurement groups. A group whose bit is clear carries no value.</description>
      <entry value="1" name="SUBEPS_SENSOR_VALID_DEPTH"><description>Depth (pressure sensor).</description></entry>
      <entry value="2" name="SUBEPS_SENSOR_VALID_ATTITUDE"><description>Roll, pitch, yaw.</description></entry>
      <entry value="4" name="SUBEPS_SENSOR_VALID_RATES"><description>Body rates p, q, r.</description></entry>
      <entry value="8" name="SUBEPS_SENSOR_VALID_SPEED"><description>Surge speed through water u.</description></entry>
      <entry value="16" name="SUBEPS_SENSOR_VALID_VEL_VW"><description>Sway and heave speeds v, w.</description></entry>
      <entry value="32" name="SUBEPS_SENSOR_VALID_STERN_PLANE"><description>Stern plane position feedback.</description></entry>
      <entry value="64" name="SUBEPS_SENSOR_VALID_SAIL_PLANE"><description>Sail plane position feedback.</description></entry>
      <entry value="128" name="SUBEPS_SENSOR_VALID_RUDDER"><description>Rudder position feedback.</description></entry>
      <entry value="256" name="SUBEPS_SENSOR_VALID_SHAFT"><description>Shaft speed.</description></entry>
      <entry value="512" name="SUBEPS_SENSOR_VALID_MBT"><description>Main ballast tank water fill.</description></entry>
      <entry value="1024" name="SUBEPS_SENSOR_VALID_HP_AIR"><description>HP air bank pressure.</description></entry>
      <entry value="2048" name="SUBEPS_SENSOR_VALID_FLOOD_SENSOR"><description>Flooding alarm sensors.</description></entry>
    </enum>
    <enum name="SUBEPS_EPS_LIMIT" bitmask="true">
      <description>Envelope limits the EPS is holding. HI/LO: upper/lower boundary of the parameter.</description>
      <entry value="1" name="SUBEPS_EPS_LIMIT_SPEED_HI"><description>Maximum speed.</description></entry>
      <entry value="2" name="SUBEPS_EPS_LIMIT_SPEED_LO"><description>Minimum speed.</description></entry>
      <entry value="4" name="SUBEPS_EPS_LIMIT_DEPTH_HI"><description>Maximum depth (deepest allowed).</description></entry>
      <entry value="8" name="SUBEPS_EPS_LIMIT_DEPTH_LO"><description>Minimum depth (shallowest allowed).</description></entry>
      <entry value="16" name="SUBEPS_EPS_LIMIT_PITCH_HI"><description>Maximum pitch (bow up).</description></entry>
      <entry value="32" name="SUBEPS_EPS_LIMIT_PITCH_LO"><description>Minimum pitch (bow down).</description></entry>
      <entry value="64" name="SUBEPS_EPS_LIMIT_OVERRIDE"><description>Operator override engaged: the soft (SOE) limits are released, only the hard limits hold.</description></entry>
    </enum>
    <enum name="SUBEPS_EPS_CHANNEL" bitmask="true">
      <description>EPS channels, for per-channel flags.</description>
      <entry value="1" name="SUBEPS_EPS_CHANNEL_SPEED"><description>Speed channel.</description></entry>
      <entry value="2" name="SUBEPS_EPS_CHANNEL_DEPTH"><description>Depth channel.</description></entry>
      <entry value="4" name="SUBEPS_EPS_CHANNEL_PITCH"><description>Pitch channel.</description></entry>
    </enum>
    <enum name="SUBEPS_SOE_BOUNDARY">
      <description>Which boundary of its SOE table the EPS limits to.</description>
      <entry value="0" name="SUBEPS_SOE_BOUNDARY_NONE"><description>No SOE table: the EPS is off.</description></entry>
      <entry value="1" name="SUBEPS_SOE_BOUNDARY_NOMINAL"><description>The nominal boundary (the SOE of the unperturbed vehicle file).</description></entry>
      <entry value="2" name="SUBEPS_SOE_BOUNDARY_ROBUST"><description>The robust boundary (built from soe_samples perturbed vehicles).</description></entry>
    </enum>
    <enum name="SUBEPS_CONTROL_MODE">
      <description>Firmware control mode.</description>
      <entry value="0" name="SUBEPS_CONTROL_MODE_SAFE"><description>Safe state after a failsafe: planes zero, rpm held, no blow.</description></entry>
      <entry value="1" name="SUBEPS_CONTROL_MODE_MANUAL"><description>Helmsman orders passed through the EPS.</description></entry>
      <entry value="2" name="SUBEPS_CONTROL_MODE_AUTOPILOT"><description>Depth / heading / speed autopilot with EPS limiting.</description></entry>
      <entry value="3" name="SUBEPS_CONTROL_MODE_RECOVERY"><description>Casualty recovery (crash stop, emergency blow, planes full rise).</description></entry>
    </enum>
    <enum name="SUBEPS_FAILSAFE" bitmask="true">
      <description>Failsafe and casualty conditions the firmware is acting on.</description>
      <entry value="1" name="SUBEPS_FAILSAFE_SENSOR_STALE"><description>Sensor frames late or missing.</description></entry>
      <entry value="2" name="SUBEPS_FAILSAFE_SENSOR_INVALID"><description>A sensor field failed validation (non-finite, outside its plausible range, a jump, stuck); its last good value is held.</description></entry>
      <entry value="4" name="SUBEPS_FAILSAFE_INTERNAL_ERROR"><description>The firmware caught an internal error (a non-finite command) and commands the safe state.</description></entry>
      <entry value="8" name="SUBEPS_FAILSAFE_ACTUATOR_DISAGREE"><description>Actuator position disagrees with command.</description></entry>
      <entry value="32" name="SUBEPS_FAILSAFE_JAM_DETECTED"><description>Plane jam detected.</description></entry>
      <entry value="64" name="SUBEPS_FAILSAFE_FLOODING_DETECTED"><description>Flooding detected.</description></entry>
      <entry value="128" name="SUBEPS_FAILSAFE_EPS_OVERRIDDEN"><description>Operator has overridden envelope protection.</description></entry>
    </enum>
    <enum name="SUBEPS_EPS_OVERRIDE">
      <description>Operator request about envelope protection.</description>
      <entry value="0" name="SUBEPS_EPS_OVERRIDE_UNCHANGED"><description>No change.</description></entry>
      <entry value="1" name="SUBEPS_EPS_OVERRIDE_ENGAGE"><description>Bypass command limiting (operator takes responsibility).</description></entry>
      <entry value="2" name="SUBEPS_EPS_OVERRIDE_RELEASE"><description>Restore command limiting.</description></entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="53000" name="MAV_CMD_SUBEPS_SET_ORDER" hasLocation="false" isDestination="false">
        <description>Depth, speed, heading and pitch orders for a submarine. NaN leaves an order unchanged.</description>
        <param index="1" label="Depth" units="m">Ordered depth, positive down.</param>
        <param index="2" label="Speed" units="kn">Ordered speed through water.</param>
        <param index="3" label="Heading" units="deg" minValue="0" maxValue="360">Ordered heading, 0 = north.</param>
        <param index="4" label="Pitch" units="deg">Ordered pitch, bow up positive.</param>
        <param index="5" label="EPS override" enum="SUBEPS_EPS_OVERRIDE">Envelope protection request.</param>
        <param index="6" label="Apply at" units="s">Simulated time the order applies from (the firmware queues it); NaN: at once.</param>
        <param index="7" label="Acknowledge">1: acknowledge the ended casualty recovery, control returns to the autopilot; NaN: no acknowledgement.</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="53000" name="SUBEPS_HIL_PLANT">
      <description>Plant to firmware: the sensor-frame fields HIL_STATE_QUATERNION lacks. Sent right after the HIL_STATE_QUATERNION with the same time_usec; together they form one lockstep sensor frame.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time of the step, equal to the paired HIL_STATE_QUATERNION.time_usec.</field>
      <field type="uint32_t" name="seq">Lockstep step index k.</field>
      <field type="uint16_t" name="valid_flags" enum="SUBEPS_SENSOR_VALID" display="bitmask">Valid measurement groups.</field>
      <field type="float" name="u" units="m/s">Surge speed through water (body x).</field>
      <field type="float" name="v" units="m/s">Sway speed through water (body y), NaN if not measured.</field>
      <field type="float" name="w" units="m/s">Heave speed through water (body z), NaN if not measured.</field>
      <field type="float" name="stern_plane" units="rad">Stern plane position.</field>
      <field type="float" name="sail_plane" units="rad">Sail plane position.</field>
      <field type="float" name="rudder" units="rad">Rudder position.</field>
      <field type="float" name="shaft_rpm" units="rpm">Shaft speed, negative astern.</field>
      <field type="float" name="mbt_fwd_water">Forward MBT group water fill, fraction 0..1.</field>
      <field type="float" name="mbt_aft_water">Aft MBT group water fill, fraction 0..1.</field>
      <field type="float" name="hp_air" units="bar">HP air bank pressure.</field>
      <field type="uint8_t" name="flood_alarm" display="bitmask">Bit k set: water detected in compartment k of the vehicle file.</field>
    </message>
    <message id="53001" name="SUBEPS_EPS_STATUS">
      <description>Firmware to GCS: envelope protection state, one per firmware tick or at a telemetry rate. The extension fields name the SOE table the state was computed against; a decoder built before them reads the message without them.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time of the tick.</field>
      <field type="uint32_t" name="seq">Firmware tick / lockstep step index.</field>
      <field type="uint8_t" name="active_limits" enum="SUBEPS_EPS_LIMIT" display="bitmask">Limits currently holding a command.</field>
      <field type="uint8_t" name="converged" enum="SUBEPS_EPS_CHANNEL" display="bitmask">Channels whose fixed-point iteration converged.</field>
      <field type="uint8_t" name="iterations">Largest fixed-point iteration count used this tick.</field>
      <field type="float" name="speed_margin" units="m/s">Speed distance to the nearest speed limit; negative beyond it.</field>
      <field type="float" name="depth_margin" units="m">Depth distance to the deep limit (the SOE's deep boundary less the EPS margin); negative beyond it.</field>
      <field type="float" name="pitch_margin" units="rad">Pitch distance to the nearest pitch limit; negative beyond it.</field>
      <field type="float" name="trim_speed" units="m/s">Predicted dynamic-trim speed.</field>
      <field type="float" name="trim_depth" units="m">Predicted dynamic-trim depth.</field>
      <field type="float" name="trim_pitch" units="rad">Predicted dynamic-trim pitch.</field>
      <field type="float" name="speed_requested" units="m/s">Speed order before limiting.</field>
      <field type="float" name="depth_requested" units="m">Depth command before limiting.</field>
      <field type="float" name="pitch_requested" units="rad">Pitch command before limiting.</field>
      <field type="float" name="speed_limited" units="m/s">Speed order after limiting.</field>
      <field type="float" name="depth_limited" units="m">Depth command after limiting.</field>
      <field type="float" name="pitch_limited" units="rad">Pitch command after limiting.</field>
      <extensions/>
      <field type="uint32_t" name="soe_table_id">SOE table the limits come from: the first 4 bytes, big-endian, of the sha256 of the table file's bytes (its first 8 hex digits; the STATUSTEXT at start-up names the same id as "table id xxxxxxxx"). 0: EPS off.</field>
      <field type="uint16_t" name="soe_samples">Robust samples the table was built from (saturates at 65535); 0 for the nominal boundary or with the EPS off.</field>
      <field type="uint8_t" name="soe_boundary" enum="SUBEPS_SOE_BOUNDARY">Boundary of the table the EPS limits to.</field>
    </message>
    <message id="53002" name="SUBEPS_BALLAST_STATUS">
      <description>Firmware to GCS: main ballast tanks, HP air and flooding.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time.</field>
      <field type="float" name="mbt_fwd_water">Forward MBT group water fill, fraction 0..1.</field>
      <field type="float" name="mbt_aft_water">Aft MBT group water fill, fraction 0..1.</field>
      <field type="float" name="hp_air" units="bar">HP air bank pressure.</field>
      <field type="float" name="blow_fwd">Forward blow valve command, 0..1.</field>
      <field type="float" name="blow_aft">Aft blow valve command, 0..1.</field>
      <field type="float" name="vent_fwd">Forward vent valve command, 0..1.</field>
      <field type="float" name="vent_aft">Aft vent valve command, 0..1.</field>
      <field type="uint8_t" name="flood_alarm" display="bitmask">Bit k set: water detected in compartment k.</field>
    </message>
  </messages>
</mavlink>
