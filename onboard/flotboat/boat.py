"""The boat: radio in, state machine, guidance, motors and telemetry out.

``Boat.step()`` does one pass: drain the UART, act on whole frames, check the
failsafes, run guidance every CONTROL_PERIOD_MS and send telemetry every
TELEMETRY_PERIOD_MS.  All times are ``clock.ticks_ms()`` values compared with
``clock.ticks_diff`` (wrap-around safe).  Hardware is reached only through the
objects passed in (see hw_machine / hw_host).

States (FLOTILLA_BOAT_STATE, docs/protocol.md): IDLE, GO, CIRCLE, FAILSAFE
(motors off while the own pose or the GCS heartbeat is missing; when both are
back the boat resumes its go command in GO, or idles if it had none), ESTOP
(latched until an explicit resume).  Only frames from the ground station
(system 255) are obeyed; replies go to the XBee address it last sent from.
A command carrying an id (COMMAND_INT z) is acted on once: a repeat of the
last one (same id, same MAV_CMD) is answered with the first result.
Onboard switching (flotboat/switching.py): from the station's switching
configuration and counts the boat draws its own switches, goes to the new
task as a go command would send it, and reports each switch.
"""



import mavlink_table as D
from flotboat import config as C
from flotboat import guidance, mavlink, switching, xbee

_INF = float("inf")

_HEARTBEAT = D.MESSAGES[D.MSG_ID_HEARTBEAT]
_COMMAND_INT = D.MESSAGES[D.MSG_ID_COMMAND_INT]
_COMMAND_ACK = D.MESSAGES[D.MSG_ID_COMMAND_ACK]
_POSE_RELAY = D.MESSAGES[D.MSG_ID_FLOTILLA_POSE_RELAY]
_BOAT_STATUS = D.MESSAGES[D.MSG_ID_FLOTILLA_BOAT_STATUS]
_RELAY_BASE_AT = [f[3] for f in _POSE_RELAY[5] if f[0] == "sysid_base"][0]   # byte offset
_SWITCH_TASKS = D.MESSAGES[D.MSG_ID_FLOTILLA_SWITCH_TASKS]
_SWITCH_EDGES = D.MESSAGES[D.MSG_ID_FLOTILLA_SWITCH_EDGES]
_COUNTS = D.MESSAGES[D.MSG_ID_FLOTILLA_COUNTS]
_SWITCH = D.MESSAGES[D.MSG_ID_FLOTILLA_SWITCH]


class Boat:
    def __init__(self, uart, left, right, clock, system_id, key=None, latch=None):
        self.uart = uart
        self.left = left
        self.right = right
        self.clock = clock
        self.sysid = system_id
        # the ground station's XBee address: the RX64 source of its last valid
        # frame; the boat sends nothing before it has heard the station
        self.gcs64 = None
        self._rx_src = None
        self.enc = mavlink.Encoder(system_id, D.BOAT_COMPONENT_ID, key)
        self.parser = mavlink.Parser(D.MESSAGES, key, self._relay_for_others)
        self.decoder = xbee.Decoder(self._on_xbee, C.XBEE_MAX_FRAME)
        now = clock.ticks_ms()
        self.last_now = now
        self.uptime_ms = 0
        self.next_control = now
        self.next_telemetry = now
        # latest own pose (m, m, rad) and when it came
        self.pose = None
        self.pose_at = now
        self.gcs_at = now
        self.gcs_seen = False
        # command state
        self.mode = D.FLOTILLA_BOAT_STATE_IDLE   # IDLE, GO or CIRCLE
        # latch: where the e-stop survives resets (flotboat/latch.py; None: nowhere)
        self.latch = latch
        self.estop = latch is not None and latch.latched()
        self.task = D.TASK_NONE
        self.target = None   # (cx m, cy m, radius m, direction +1 ccw / -1 cw, speed m/s or 0)
        self.last_seq = 0
        # the last command that carried an id (docs/protocol.md "Command ids"):
        # its id, MAV_CMD and result; a repeat is answered alike, not acted on
        self.cmd_id = 0
        self.cmd_number = 0
        self.cmd_result = 0
        self.failsafe = 0
        self.thrust = (0, 0)
        self.guide = guidance.Guidance()
        self.pose_seq = 0       # own poses received (the guidance differences new ones)
        self._guide_seq = 0
        self._guide_at = now
        self.ignored = 0     # well-formed messages that are not for this boat
        self.switcher = switching.Switcher(system_id)
        self._set_motors(0, 0)

    # --- loop ------------------------------------------------------------------
    def step(self):
        # drain the UART: any() may say 1 however many bytes wait (on some
        # ports), so read again until it is empty, at most UART_MAX_READS times
        for _ in range(C.UART_MAX_READS):
            n = self.uart.any()
            if not n:
                break
            data = self.uart.read(n)
            if not data:
                break
            self.decoder.feed(data)
        now = self.clock.ticks_ms()
        diff = self.clock.ticks_diff
        self.uptime_ms += diff(now, self.last_now)
        self.last_now = now
        self._update_failsafe(now)
        sw = self.switcher
        if sw.have_counts or sw.armed or sw.due is not None:   # else poll() would say -1
            dst = sw.poll(now, self.task, self.state(), self.clock, self.uptime_ms)
            if dst >= 0:
                self._switch_to(dst, now)
        if diff(now, self.next_control) >= 0:
            self._control()
            nxt = self.clock.ticks_add(self.next_control, C.CONTROL_PERIOD_MS)
            if diff(now, nxt) >= 0:   # fell behind: no burst of catch-up steps
                nxt = self.clock.ticks_add(now, C.CONTROL_PERIOD_MS)
            self.next_control = nxt
        if diff(now, self.next_telemetry) >= 0:
            self._telemetry(now)
            nxt = self.clock.ticks_add(self.next_telemetry, C.TELEMETRY_PERIOD_MS)
            if diff(now, nxt) >= 0:
                nxt = self.clock.ticks_add(now, C.TELEMETRY_PERIOD_MS)
            self.next_telemetry = nxt

    def idle_ms(self):
        """How many ms after the last ``step()`` a step with no byte waiting on the UART
        still does nothing but add to the uptime (so a loop may skip it); 0: the next
        step may act, whenever it runs.

        The deadlines are the next control and telemetry ticks and the instants at
        which the pose and heartbeat timeouts and their age limits pass; one already
        passed at the last step had its effect then. With onboard switching on
        (counts held or a draw armed) any step may act. The HIL's host agent steps
        a boat only when bytes came or this is due (hil_tests/agents/inprocess.py);
        a board's loop steps every pass.
        """
        sw = self.switcher
        if sw.have_counts or sw.armed:
            return 0
        if self.thrust != (0, 0):
            st = self.state()
            if st != D.FLOTILLA_BOAT_STATE_GO and st != D.FLOTILLA_BOAT_STATE_CIRCLE:
                return 0    # (never so after a step: its motors are cut at once)
        diff = self.clock.ticks_diff
        last = self.last_now
        ms = diff(self.next_control, last)
        d = diff(self.next_telemetry, last)
        if d < ms:
            ms = d
        age = diff(last, self.pose_at)
        d = C.POSE_TIMEOUT_MS + 1 - age
        if 0 < d < ms:
            ms = d
        d = C.AGE_LIMIT_MS + 1 - age
        if 0 < d < ms:
            ms = d
        age = diff(last, self.gcs_at)
        d = C.GCS_TIMEOUT_MS + 1 - age
        if 0 < d < ms:
            ms = d
        d = C.AGE_LIMIT_MS + 1 - age
        if 0 < d < ms:
            ms = d
        return ms if ms > 0 else 0

    def state(self):
        if self.estop:
            return D.FLOTILLA_BOAT_STATE_ESTOP
        if self.failsafe:
            return D.FLOTILLA_BOAT_STATE_FAILSAFE
        return self.mode

    # --- failsafes and control ---------------------------------------------------
    def _update_failsafe(self, now):
        diff = self.clock.ticks_diff
        # an age past the limit is held there, so that after 2**29 ms of
        # silence ticks_diff cannot wrap it back to a fresh-looking one
        pose_age = diff(now, self.pose_at)
        if pose_age > C.AGE_LIMIT_MS:
            self.pose_at = self.clock.ticks_add(now, -C.AGE_LIMIT_MS)
            pose_age = C.AGE_LIMIT_MS
        gcs_age = diff(now, self.gcs_at)
        if gcs_age > C.AGE_LIMIT_MS:
            self.gcs_at = self.clock.ticks_add(now, -C.AGE_LIMIT_MS)
            gcs_age = C.AGE_LIMIT_MS
        fs = 0
        if self.pose is None or pose_age > C.POSE_TIMEOUT_MS:
            fs |= D.FLOTILLA_FAILSAFE_POSE_LOST
        if self.gcs_seen and gcs_age > C.GCS_TIMEOUT_MS:
            fs |= D.FLOTILLA_FAILSAFE_GCS_LOST
        if self.failsafe and not fs and self.mode == D.FLOTILLA_BOAT_STATE_CIRCLE:
            self.mode = D.FLOTILLA_BOAT_STATE_GO   # resume the go command from scratch
        self.failsafe = fs
        if not fs and not self.estop and (self.mode == D.FLOTILLA_BOAT_STATE_GO
                                          or self.mode == D.FLOTILLA_BOAT_STATE_CIRCLE):
            return      # state() is GO or CIRCLE
        if self.thrust != (0, 0):
            self._set_motors(0, 0)   # at once, not at the next control tick

    def _control(self):
        st = self.state()
        if (st != D.FLOTILLA_BOAT_STATE_GO and st != D.FLOTILLA_BOAT_STATE_CIRCLE
                or self.uptime_ms < C.ESC_ARM_MS):   # the ESCs arm on neutral after power-up
            self._set_motors(0, 0)
            return
        if self.pose_seq != self._guide_seq:   # a new own pose since the last tick
            dt = self.clock.ticks_diff(self.pose_at, self._guide_at) / 1000.0
            x, y, yaw = self.pose
            self.guide.observe(x, y, yaw, dt)
            self._guide_seq = self.pose_seq
            self._guide_at = self.pose_at
        cx, cy, radius, direction, speed = self.target
        circling = st == D.FLOTILLA_BOAT_STATE_CIRCLE
        l, r, dist = self.guide.command(cx, cy, radius, direction, speed, circling,
                                        C.CONTROL_PERIOD_MS / 1000.0)
        if not circling and abs(dist - radius) < C.CAPTURE_BAND_MM / 1000.0:
            self.mode = D.FLOTILLA_BOAT_STATE_CIRCLE
        self._set_motors(l, r)

    def _switch_to(self, dst, now):
        """Our own switch (onboard switching): go to task ``dst`` and report it."""
        sw = self.switcher
        cx, cy = sw.pos[dst]
        self.task = dst
        self.target = (cx, cy, abs(sw.radius), -1 if sw.radius > 0 else 1, 0.0)
        self.guide.new_task()
        self.mode = D.FLOTILLA_BOAT_STATE_GO
        self.next_control = now
        self._send(D.MSG_ID_FLOTILLA_SWITCH, _SWITCH, sw.report_values())

    def _set_motors(self, l, r):
        self.thrust = (l, r)
        self.left.set(l)
        self.right.set(r)

    # --- radio in ------------------------------------------------------------------
    def _on_xbee(self, frame_data):
        rx = xbee.parse_rx64(frame_data)
        if rx is None:
            self.ignored += 1   # TX status, modem status, AT responses...
            return
        self._rx_src = rx[0]
        for msgid, sysid, compid, seq, payload in self.parser.parse(rx[3]):
            self._on_message(msgid, sysid, compid, seq, payload)

    def _relay_for_others(self, msgid, buf, at, plen):
        """A pose relay none of whose slots is this boat's (read before any check)."""
        if msgid != D.MSG_ID_FLOTILLA_POSE_RELAY:
            return False
        base = buf[at + _RELAY_BASE_AT] if plen > _RELAY_BASE_AT else 0   # trailing zeros cut
        return not 0 <= self.sysid - base < D.POSE_SLOTS

    def _on_message(self, msgid, sysid, compid, seq, payload):
        if sysid != D.GCS_SYSTEM_ID:
            self.ignored += 1   # only the ground station is obeyed
            return
        self.gcs64 = self._rx_src
        now = self.clock.ticks_ms()
        if msgid == D.MSG_ID_FLOTILLA_POSE_RELAY:
            m = mavlink.unpack(_POSE_RELAY, payload)
            slot = self.sysid - m["sysid_base"]
            if 0 <= slot < D.POSE_SLOTS and m["x"][slot] != D.POSE_EMPTY:
                self.pose = (m["x"][slot] / 1000.0, m["y"][slot] / 1000.0,
                             m["yaw"][slot] / D.YAW_SCALE)
                self.pose_at = now
                self.pose_seq = (self.pose_seq + 1) & 0xFFFF
            return
        if msgid == D.MSG_ID_HEARTBEAT:
            m = mavlink.unpack(_HEARTBEAT, payload)
            if m["type"] == D.MAV_TYPE_GCS:
                self.gcs_at = now
                self.gcs_seen = True
            return
        if msgid == D.MSG_ID_FLOTILLA_COUNTS:
            self.switcher.on_counts(mavlink.unpack(_COUNTS, payload), now)
            return
        if msgid == D.MSG_ID_FLOTILLA_SWITCH_TASKS:
            self.switcher.on_tasks(mavlink.unpack(_SWITCH_TASKS, payload))
            return
        if msgid == D.MSG_ID_FLOTILLA_SWITCH_EDGES:
            self.switcher.on_edges(mavlink.unpack(_SWITCH_EDGES, payload))
            return
        if msgid == D.MSG_ID_COMMAND_INT:
            m = mavlink.unpack(_COMMAND_INT, payload)
            if m["target_system"] != self.sysid and m["target_system"] != 0:
                self.ignored += 1
                return
            z = m["z"]   # the command id, 1..COMMAND_ID_MAX; anything else: none
            cid = int(z) if 1.0 <= z <= C.COMMAND_ID_MAX and z == int(z) else 0
            if cid and cid == self.cmd_id and m["command"] == self.cmd_number:
                if m["target_system"] == 0:
                    return   # a repeated broadcast: acted on and answered once
                result = self.cmd_result   # a retry: the first answer again, no action
            else:
                result = self._on_command(m)
                if cid:
                    self.cmd_id = cid
                    self.cmd_number = m["command"]
                    self.cmd_result = result
                if result == D.MAV_RESULT_ACCEPTED:
                    self.last_seq = (cid if cid else seq) & 0xFF
            self._send(D.MSG_ID_COMMAND_ACK, _COMMAND_ACK, {
                "command": m["command"], "result": result, "result_param2": cid if cid else seq,
                "target_system": sysid, "target_component": compid})
            self._update_failsafe(now)
            return
        self.ignored += 1

    def _on_command(self, m):
        cmd = m["command"]
        p1 = m["param1"]
        if cmd == D.MAV_CMD_NAV_LOITER_UNLIM:
            # go to the task and circle it (docs/protocol.md): frame LOCAL_ENU,
            # x, y metres * 1e4 (tank frame), param1 task index, param2 speed
            # m/s (0 default), param3 radius m, positive clockwise from above.
            radius = m["param3"]
            if self.estop or m["frame"] != D.MAV_FRAME_LOCAL_ENU or not 0.0 < abs(radius) < _INF:
                return D.MAV_RESULT_DENIED     # e-stopped, wrong frame, radius 0, NaN or infinite
            direction = -1 if radius > 0 else 1
            radius = abs(radius)
            speed = m["param2"]
            if not speed > 0.0:
                speed = 0.0
            elif speed > C.FULL_SPEED_MMPS / 1000.0:
                speed = C.FULL_SPEED_MMPS / 1000.0
            task = int(p1) if p1 == p1 and 0 <= p1 < D.TASK_NONE else D.TASK_NONE
            self.task = task
            self.target = (m["x"] / D.COMMAND_XY_SCALE, m["y"] / D.COMMAND_XY_SCALE,
                           radius, direction, speed)
            self.guide.new_task()
            self.mode = D.FLOTILLA_BOAT_STATE_GO
            self.next_control = self.clock.ticks_ms()   # act at once
            return D.MAV_RESULT_ACCEPTED
        if cmd == D.MAV_CMD_COMPONENT_ARM_DISARM and p1 == 1.0:
            if self.estop:                   # resume: clears the latch, boat idles
                self._set_estop(False)
                self.mode = D.FLOTILLA_BOAT_STATE_IDLE
            return D.MAV_RESULT_ACCEPTED     # not e-stopped: no change
        if cmd == D.MAV_CMD_DO_FLIGHTTERMINATION or cmd == D.MAV_CMD_COMPONENT_ARM_DISARM:
            if cmd == D.MAV_CMD_DO_FLIGHTTERMINATION and not p1 > 0.5:
                return D.MAV_RESULT_FAILED   # "terminate: no" changes nothing
            self._set_estop(True)            # e-stop (or disarm), latched
            self.mode = D.FLOTILLA_BOAT_STATE_IDLE
            self._set_motors(0, 0)
            return D.MAV_RESULT_ACCEPTED
        if cmd == D.MAV_CMD_DO_PAUSE_CONTINUE:
            if self.estop:
                return D.MAV_RESULT_DENIED
            if p1 == 0.0:                    # hold: motors off, task kept, not latched
                self.mode = D.FLOTILLA_BOAT_STATE_IDLE
                self._set_motors(0, 0)
                return D.MAV_RESULT_ACCEPTED
            if p1 != 1.0 or self.target is None:
                return D.MAV_RESULT_DENIED     # not "continue" (0.5, NaN...), or no task kept
            self.mode = D.FLOTILLA_BOAT_STATE_GO   # continue the last go command
            self.next_control = self.clock.ticks_ms()
            return D.MAV_RESULT_ACCEPTED
        return D.MAV_RESULT_UNSUPPORTED

    def _set_estop(self, on):
        if self.latch is not None and on != self.estop:
            self.latch.store(on)
        self.estop = on

    # --- radio out ---------------------------------------------------------------
    def _send(self, msgid, msgdef, values):
        if self.gcs64 is None:
            return   # not heard the ground station yet: stay silent
        if self.parser.timestamp > self.enc.timestamp:
            self.enc.timestamp = self.parser.timestamp   # signing clock follows the station
        frame = self.enc.frame(msgid, msgdef, values)
        self.uart.write(xbee.encode(xbee.tx64(self.gcs64, frame)))

    def _telemetry(self, now):
        st = self.state()
        if st == D.FLOTILLA_BOAT_STATE_ESTOP:
            status = D.MAV_STATE_EMERGENCY
        elif st == D.FLOTILLA_BOAT_STATE_FAILSAFE:
            status = D.MAV_STATE_CRITICAL
        elif st == D.FLOTILLA_BOAT_STATE_IDLE:
            status = D.MAV_STATE_STANDBY
        else:
            status = D.MAV_STATE_ACTIVE
        base = D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if not self.estop:
            base |= D.MAV_MODE_FLAG_SAFETY_ARMED
        if st == D.FLOTILLA_BOAT_STATE_GO or st == D.FLOTILLA_BOAT_STATE_CIRCLE:
            base |= D.MAV_MODE_FLAG_GUIDED_ENABLED
        custom = ((st << D.CUSTOM_MODE_STATE_SHIFT) | (self.task << D.CUSTOM_MODE_TASK_SHIFT)
                  | (self.failsafe << D.CUSTOM_MODE_FAILSAFE_SHIFT))
        self._send(D.MSG_ID_HEARTBEAT, _HEARTBEAT, {
            "custom_mode": custom, "type": D.MAV_TYPE_SURFACE_BOAT,
            "autopilot": D.MAV_AUTOPILOT_GENERIC, "base_mode": base,
            "system_status": status, "mavlink_version": 3})
        age = C.AGE_LIMIT_MS
        if self.pose is not None:
            age = self.clock.ticks_diff(now, self.pose_at)   # held <= AGE_LIMIT_MS
            if age > C.AGE_LIMIT_MS:
                age = C.AGE_LIMIT_MS
        drops = self.parser.drops
        self._send(D.MSG_ID_FLOTILLA_BOAT_STATUS, _BOAT_STATUS, {
            "time_boot_ms": self.uptime_ms & 0xFFFFFFFF,
            "pose_age_ms": age,
            "rx_dropped_xbee": (self.decoder.dropped + self.decoder.junk) & 0xFFFF,
            "rx_bad_crc": (drops[mavlink.DROP_CRC] + drops[mavlink.DROP_SHORT]
                           + drops[mavlink.DROP_MAGIC] + drops[mavlink.DROP_INCOMPAT]) & 0xFFFF,
            "rx_bad_signature": drops[mavlink.DROP_SIGNATURE] & 0xFFFF,
            "thrust_left": self.thrust[0], "thrust_right": self.thrust[1],
            "state": st, "task": self.task, "last_command_seq": self.last_seq,
            "failsafe": self.failsafe})
        if self.switcher.repeats:        # the last switch report again (it may have been lost)
            self.switcher.repeats -= 1
            self._send(D.MSG_ID_FLOTILLA_SWITCH, _SWITCH, self.switcher.report_values())
