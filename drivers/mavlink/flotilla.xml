<?xml version="1.0"?>
<!--
  Flotilla MAVLink 2 dialect: common.xml plus the two messages it lacks.
  The wire protocol (which standard messages and commands Flotilla uses and
  what each field means) is described in docs/protocol.md.

  Message ids 44660..44669 are reserved for this dialect. They clash with no
  message of pymavlink's shipped dialects (common 0..12920, ardupilotmega
  150..11060, icarous 42000..42001, cubepilot 50001.., csAirLink 52000..,
  storm32 60000..).

  Bindings are generated from this file by pymavlink's mavgen; never edit
  generated code, never commit it (drivers/mavlink/codegen.py).
-->
<mavlink>
  <include>common.xml</include>
  <dialect>44</dialect>
  <enums>
    <enum name="FLOTILLA_BOAT_STATE">
      <description>What a boat is doing. Reported in FLOTILLA_BOAT_STATUS.state and in bits 0..7 of HEARTBEAT.custom_mode.</description>
      <entry value="0" name="FLOTILLA_BOAT_STATE_IDLE">
        <description>Motors off, waiting for a go command (after boot, after a hold, after a resume from e-stop).</description>
      </entry>
      <entry value="1" name="FLOTILLA_BOAT_STATE_GO">
        <description>Travelling to the commanded task's circle.</description>
      </entry>
      <entry value="2" name="FLOTILLA_BOAT_STATE_CIRCLE">
        <description>Holding the circle of the commanded radius around the commanded task.</description>
      </entry>
      <entry value="3" name="FLOTILLA_BOAT_STATE_FAILSAFE">
        <description>Motors off because poses or the ground station's heartbeat stopped (see FLOTILLA_FAILSAFE). Clears by itself when both are back; the boat then resumes its last go command.</description>
      </entry>
      <entry value="4" name="FLOTILLA_BOAT_STATE_ESTOP">
        <description>Emergency stop: motors off, latched until MAV_CMD_COMPONENT_ARM_DISARM with param1=1 (resume).</description>
      </entry>
    </enum>
    <enum name="FLOTILLA_FAILSAFE" bitmask="true">
      <description>Failsafe causes active on a boat (bitmask).</description>
      <entry value="1" name="FLOTILLA_FAILSAFE_POSE_LOST">
        <description>No pose of this boat arrived for longer than the pose timeout (default 1 s).</description>
      </entry>
      <entry value="2" name="FLOTILLA_FAILSAFE_GCS_LOST">
        <description>The ground station's heartbeat has been missing longer than the heartbeat timeout (default 3 s); never set before the first heartbeat was seen.</description>
      </entry>
    </enum>
    <enum name="FLOTILLA_COUNTS_FLAGS" bitmask="true">
      <description>FLOTILLA_COUNTS.flags.</description>
      <entry value="1" name="FLOTILLA_COUNTS_FLAGS_ENABLED">
        <description>The mission runs: boats draw their own switches (clear before the start, after the end and while paused).</description>
      </entry>
      <entry value="2" name="FLOTILLA_COUNTS_FLAGS_SETTLED_ONLY">
        <description>Transit-aware: a boat draws switches only while circling (CIRCLE), not in transit (GO).</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="44660" name="FLOTILLA_POSE_RELAY">
      <description>Motion-capture poses of up to 8 boats in one broadcast from the ground station. Slot i holds the pose of the boat whose MAVLink system id is sysid_base + i; a slot whose x is INT16_MIN (-32768) is empty (boat absent or not tracked in this frame). A fleet larger than 8 (or with non-consecutive system ids) is sent as several messages carrying the same frame. Positions are in the tank frame (x along the long side, y to its left, z up), millimetres, so the tank must fit in +-32.767 m. One message signed is 76 bytes: it fits one XBee 802.15.4 (100 B) or Zigbee (84 B unicast, 92 B broadcast) RF payload.</description>
      <field type="int16_t[8]" name="x" units="mm">Boat x position, tank frame. INT16_MIN: empty slot.</field>
      <field type="int16_t[8]" name="y" units="mm">Boat y position, tank frame.</field>
      <field type="int16_t[8]" name="yaw">Boat yaw in units of 1e-4 rad, counter-clockwise from +x, wrapped to [-31416, 31416] (-pi..pi).</field>
      <field type="uint16_t" name="frame">Motion-capture frame number modulo 65536; the same for every message of one relay cycle.</field>
      <field type="uint8_t" name="sysid_base">System id of the boat in slot 0 (1..254).</field>
    </message>
    <message id="44661" name="FLOTILLA_BOAT_STATUS">
      <description>Boat telemetry, sent by each boat at 1 Hz next to its HEARTBEAT.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Boat clock (ms since boot, wraps).</field>
      <field type="uint16_t" name="pose_age_ms" units="ms">Time since this boat's last pose arrived, saturating at 65535.</field>
      <field type="uint16_t" name="rx_dropped_xbee">Received XBee API frames dropped (bad checksum, bad length, garbage between frames), wraps at 65536.</field>
      <field type="uint16_t" name="rx_bad_crc">Received MAVLink frames dropped for a bad CRC, wraps at 65536.</field>
      <field type="uint16_t" name="rx_bad_signature">Received MAVLink frames dropped for a missing or bad signature, wraps at 65536.</field>
      <field type="int16_t" name="thrust_left" units="d%">Left thruster command, -1000..1000 (per mille of full thrust, positive forward).</field>
      <field type="int16_t" name="thrust_right" units="d%">Right thruster command, -1000..1000 (per mille of full thrust, positive forward).</field>
      <field type="uint8_t" name="state" enum="FLOTILLA_BOAT_STATE">Current state.</field>
      <field type="uint8_t" name="task">Task index of the last go command, 255 if none yet.</field>
      <field type="uint8_t" name="last_command_seq">Low 8 bits of the command id (COMMAND_INT.z, 1..65535, echoed whole in COMMAND_ACK.result_param2) of the last command accepted; for a command without an id, the seq byte of its COMMAND_INT frame header.</field>
      <field type="uint8_t" name="failsafe" enum="FLOTILLA_FAILSAFE" display="bitmask">Failsafe causes active now.</field>
    </message>
    <message id="44662" name="FLOTILLA_SWITCH_TASKS">
      <description>Onboard switching (mission switching: onboard), ground station -> boats, broadcast every few seconds: the task table of one switching configuration. With FLOTILLA_SWITCH_EDGES it gives each boat what it needs to draw its own switches from the live counts of FLOTILLA_COUNTS. A boat (re)seeds its switching generator from seed and its own system id whenever config changes. Slots n_tasks..7 are unused (0).</description>
      <field type="uint32_t" name="seed">Seed of the boats' switching generators (each boat mixes in its system id).</field>
      <field type="float" name="radius" units="m">Circle radius for a task the boat switches to: positive clockwise seen from above, negative counter-clockwise (as MAV_CMD_NAV_LOITER_UNLIM param3).</field>
      <field type="int16_t[8]" name="x" units="mm">Task centre x, tank frame.</field>
      <field type="int16_t[8]" name="y" units="mm">Task centre y, tank frame.</field>
      <field type="uint8_t" name="n_tasks">Number of tasks, 1..8.</field>
      <field type="uint8_t" name="n_edges">Number of undirected edges in the task graph, 1..8 (sent in FLOTILLA_SWITCH_EDGES).</field>
      <field type="uint8_t" name="config">Configuration id, 1..255: the same in every FLOTILLA_SWITCH_TASKS, FLOTILLA_SWITCH_EDGES and FLOTILLA_COUNTS of one configuration.</field>
    </message>
    <message id="44663" name="FLOTILLA_SWITCH_EDGES">
      <description>Onboard switching, ground station -> boats, broadcast with FLOTILLA_SWITCH_TASKS: up to 4 edges {i, j} of the task graph with their gains and beta (docs/protocol.md "Onboard switching"; the rates are a_ij = k_fwd X_i - beta X_i X_j for i -> j and a_ji = k_rev X_j - beta X_i X_j for j -> i, a negative one reversed). Slot s is edge edge_base + s; slots past n_edges are unused.</description>
      <field type="float[4]" name="k_fwd" units="1/s">K[j, i]: gain of the flow from task i to task j.</field>
      <field type="float[4]" name="k_rev" units="1/s">K[i, j]: gain of the flow from task j to task i.</field>
      <field type="float[4]" name="beta">Edge coefficient beta_ij = beta_ji, 1/(s*robot).</field>
      <field type="uint8_t[4]" name="i">First task of the edge (0-based).</field>
      <field type="uint8_t[4]" name="j">Second task of the edge (0-based).</field>
      <field type="uint8_t" name="edge_base">Edge index of slot 0.</field>
      <field type="uint8_t" name="n_edges">Total number of edges of the configuration (as in FLOTILLA_SWITCH_TASKS).</field>
      <field type="uint8_t" name="config">Configuration id, 1..255.</field>
    </message>
    <message id="44664" name="FLOTILLA_COUNTS">
      <description>Onboard switching, ground station -> boats, broadcast at once when the counts X change and repeated at switching.counts_rate_hz: the live number of boats counted at each task. epoch increases (mod 65536) with every change; a boat redraws its switching clock when it changes and stops switching when no FLOTILLA_COUNTS of its configuration came for the counts timeout (2 s).</description>
      <field type="uint16_t" name="epoch">Counts epoch, +1 (mod 65536) on every change of x.</field>
      <field type="uint8_t[8]" name="x">Boats counted at task 0..7 (X).</field>
      <field type="uint8_t" name="config">Configuration id these counts go with, 1..255.</field>
      <field type="uint8_t" name="flags" enum="FLOTILLA_COUNTS_FLAGS" display="bitmask">Switching enabled, transit-aware.</field>
    </message>
    <message id="44665" name="FLOTILLA_SWITCH">
      <description>Onboard switching, boat -> ground station: the boat switched from task src to task dst on its own draw. Sent at the switch and again with the next two telemetry cycles; switches counts every switch since boot, so the station counts lost reports too and ignores repeats.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Boat clock at the switch (ms since boot, wraps).</field>
      <field type="uint16_t" name="switches">Switches this boat made since boot (wraps at 65536).</field>
      <field type="uint16_t" name="epoch">Epoch of the FLOTILLA_COUNTS the decision was drawn on.</field>
      <field type="uint8_t" name="src">Task left (0-based).</field>
      <field type="uint8_t" name="dst">Task the boat now goes to (0-based).</field>
    </message>
  </messages>
</mavlink>
