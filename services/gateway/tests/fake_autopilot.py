#!/usr/bin/env python3
"""A pymavlink autopilot for the gateway's tests: PX4 or ArduPilot copter behaviour, enough of it
to check the gateway's sequences (arming, modes, take-off, land), its setpoint stream and its
heartbeat, while being fed garbage.

usage: fake_autopilot.py PORT px4|ardupilot [--refuse-arm] [--seconds S] [--sign HEXKEY]

Listens on udpin:127.0.0.1:PORT as system 1 component 1. Every check prints "ok: ..." or
"FAIL: ..."; the last line is a JSON summary ("summary: {...}"). Exit code 0 when every check
passed. With --sign, MAVLink 2 signing is on both ways (pymavlink then drops unsigned frames), and
with the garbage go an unsigned HEARTBEAT and one signed with a wrong key, both claiming an
ArduPilot in LAND: the gateway must count and ignore them.

Behaviour (what PX4 v1.14 / ArduCopter 4.5 do, simplified):
* PX4: ARM accepted on the ground (TEMPORARILY_REJECTED with --refuse-arm); NAV_TAKEOFF needs
  armed, param7 is AMSL (home AMSL 0 m here), NaN -> 2.5 m; AUTO.TAKEOFF then AUTO.LOITER at the
  altitude; DO_SET_MODE OFFBOARD needs a setpoint within the last 0.5 s (else
  TEMPORARILY_REJECTED); NAV_LAND -> AUTO.LAND; on the ground after landing it disarms.
* ArduCopter: DO_SET_MODE GUIDED / GUIDED_NOGPS / LAND; ARM; NAV_TAKEOFF needs GUIDED and armed,
  param7 is the altitude above home; LAND descends and disarms on the ground.
"""
import json
import math
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
PX4_AUTO, PX4_OFFBOARD = 4, 6
PX4_TAKEOFF, PX4_LOITER, PX4_LAND = 2, 3, 6
APM_GUIDED, APM_LAND, APM_GUIDED_NOGPS, APM_STABILIZE = 4, 9, 20, 0

failures = []


def check(cond, what):
    print(("ok: " if cond else "FAIL: ") + what, flush=True)
    if not cond:
        failures.append(what)


class Autopilot:
    def __init__(self, port, kind, refuse_arm, sign_key=None):
        self.kind = kind
        self.refuse_arm = refuse_arm
        self.m = mavutil.mavlink_connection(
            "udpin:127.0.0.1:%d" % port, source_system=1, source_component=1
        )
        self.signed = sign_key is not None
        if self.signed:
            self.m.setup_signing(sign_key, sign_outgoing=True, link_id=1)
        self.armed = False
        self.alt = 0.0
        self.target_alt = None
        self.main, self.sub = (PX4_AUTO, PX4_LOITER) if kind == "px4" else (APM_STABILIZE, 0)
        self.last_setpoint = -1e9
        self.setpoint_times = []  # (time, mode-is-offboard)
        self.setpoint_types = set()
        self.commands = []  # names in order
        self.gateway_heartbeats = []
        self.gateway_hb = None
        self.vision = 0
        self.bad = 0
        self.garbage_sent = False
        self.landed_after_land = False

    # ------------------------------------------------------------------ state
    def custom_mode(self):
        if self.kind == "px4":
            return (self.sub << 24) | (self.main << 16)
        return self.main

    def offboard(self):
        if self.kind == "px4":
            return self.main == PX4_OFFBOARD
        return self.main in (APM_GUIDED, APM_GUIDED_NOGPS)

    def landing(self):
        if self.kind == "px4":
            return self.main == PX4_AUTO and self.sub == PX4_LAND
        return self.main == APM_LAND

    def step(self, dt):
        if self.target_alt is not None and self.armed and not self.landing():
            d = self.target_alt - self.alt
            self.alt += max(-dt, min(dt, d)) * 2.0  # 2 m/s climb
            if abs(self.target_alt - self.alt) < 0.02:
                self.alt = self.target_alt
                if self.kind == "px4" and (self.main, self.sub) == (PX4_AUTO, PX4_TAKEOFF):
                    self.sub = PX4_LOITER
        if self.landing() and self.armed:
            self.alt = max(0.0, self.alt - 1.0 * dt)
            if self.alt == 0.0:
                self.armed = False
                self.target_alt = None
                self.landed_after_land = True

    # ------------------------------------------------------------------ wire
    def send_heartbeat(self):
        base = CUSTOM | (ARMED if self.armed else 0)
        ap = mavlink.MAV_AUTOPILOT_PX4 if self.kind == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        self.m.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, ap, base, self.custom_mode(),
                                  mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY)

    def send_telemetry(self, t):
        ms = int(t * 1000) & 0xFFFFFFFF
        self.m.mav.attitude_send(ms, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0)
        self.m.mav.local_position_ned_send(ms, 0.0, 0.0, -self.alt, 0.0, 0.0, 0.0)
        landed = mavlink.MAV_LANDED_STATE_IN_AIR if self.alt > 0.05 else mavlink.MAV_LANDED_STATE_ON_GROUND
        self.m.mav.extended_sys_state_send(0, landed)
        if self.kind == "px4":
            # The local origin is 100 m AMSL: PX4's take-off param7 is AMSL.
            self.m.mav.altitude_send(int(t * 1e6), self.alt, 100.0 + self.alt, self.alt, self.alt, float("nan"), self.alt)
        self.m.mav.distance_sensor_send(ms, 20, 400, int(self.alt * 100), mavlink.MAV_DISTANCE_SENSOR_ULTRASOUND,
                                        0, mavlink.MAV_SENSOR_ROTATION_PITCH_270, 0)

    def send_garbage(self):
        self.m.write(b"\x00\x01garbage that is not mavlink\xff\xfe")
        frame = bytearray(self.m.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, 0, 0, 0, 0).pack(self.m.mav))
        frame[-1] ^= 0x5A
        self.m.write(bytes(frame))
        if self.signed:
            self.send_unsigned_and_forged()
        self.garbage_sent = True

    def send_unsigned_and_forged(self):
        """Two heartbeats a signing gateway must not believe: unsigned, and signed with a key
        that is not the link's (an intruder's). Both claim another autopilot in LAND, so
        accepting either would show in the gateway's state."""
        plain = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        forged = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        forged.signing.secret_key = bytes(32)
        forged.signing.sign_outgoing = True
        forged.signing.link_id = 1
        # MAVLink signing time: 10 us units since 2015-01-01, fresh so only the key is wrong.
        forged.signing.timestamp = int((time.time() - 1420070400) * 100000)
        for mav in (plain, forged):
            hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                   CUSTOM, APM_LAND, mavlink.MAV_STATE_ACTIVE, 3)
            self.m.write(hb.pack(mav))

    def ack(self, cmd, result):
        self.m.mav.command_ack_send(cmd, result)

    def on_command(self, c, now):
        cmd = c.command
        R = mavlink
        if cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.commands.append("INTERVAL")
            return self.ack(cmd, R.MAV_RESULT_ACCEPTED)
        if cmd == R.MAV_CMD_REQUEST_MESSAGE and int(c.param1) == R.MAVLINK_MSG_ID_HEARTBEAT:
            # A gateway that starts looks for its autopilot: answered as PX4 and ArduPilot do.
            self.commands.append("REQUEST_HEARTBEAT")
            self.ack(cmd, R.MAV_RESULT_ACCEPTED)
            return self.send_heartbeat()
        if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            self.commands.append("ARM" if c.param1 == 1 else "DISARM")
            if self.refuse_arm:
                return self.ack(cmd, R.MAV_RESULT_TEMPORARILY_REJECTED)
            if self.kind == "ardupilot" and self.main not in (APM_GUIDED, APM_GUIDED_NOGPS):
                return self.ack(cmd, R.MAV_RESULT_FAILED)
            self.armed = c.param1 == 1
            return self.ack(cmd, R.MAV_RESULT_ACCEPTED)
        if cmd == R.MAV_CMD_NAV_TAKEOFF:
            self.commands.append("TAKEOFF")
            if not self.armed or (self.kind == "ardupilot" and self.main != APM_GUIDED):
                return self.ack(cmd, R.MAV_RESULT_TEMPORARILY_REJECTED)
            self.target_alt = 2.5 if math.isnan(c.param7) else c.param7
            self.takeoff_param7 = c.param7
            if self.kind == "px4":
                self.main, self.sub = PX4_AUTO, PX4_TAKEOFF
            return self.ack(cmd, R.MAV_RESULT_ACCEPTED)
        if cmd == R.MAV_CMD_NAV_LAND:
            self.commands.append("LAND")
            if self.kind == "px4":
                self.main, self.sub = PX4_AUTO, PX4_LAND
                return self.ack(cmd, R.MAV_RESULT_ACCEPTED)
            return self.ack(cmd, R.MAV_RESULT_UNSUPPORTED)
        if cmd == R.MAV_CMD_DO_SET_MODE:
            main, sub = int(c.param2), int(c.param3)
            if self.kind == "px4":
                name = {PX4_OFFBOARD: "OFFBOARD"}.get(main, "MODE%d.%d" % (main, sub))
                if main == PX4_AUTO and sub == PX4_LAND:
                    name = "AUTO.LAND"
                self.commands.append(name)
                if main == PX4_OFFBOARD and now - self.last_setpoint > 0.5:
                    return self.ack(cmd, R.MAV_RESULT_TEMPORARILY_REJECTED)
                if name == "OFFBOARD" or name == "AUTO.LAND":
                    self.main, self.sub = main, sub
                    return self.ack(cmd, R.MAV_RESULT_ACCEPTED)
                return self.ack(cmd, R.MAV_RESULT_DENIED)
            name = {APM_GUIDED: "GUIDED", APM_GUIDED_NOGPS: "GUIDED_NOGPS", APM_LAND: "LAND"}.get(main, "MODE%d" % main)
            self.commands.append(name)
            if main in (APM_GUIDED, APM_GUIDED_NOGPS, APM_LAND):
                self.main = main
                return self.ack(cmd, R.MAV_RESULT_ACCEPTED)
            return self.ack(cmd, R.MAV_RESULT_DENIED)
        self.commands.append("CMD%d" % cmd)
        self.ack(cmd, R.MAV_RESULT_UNSUPPORTED)

    def run(self, seconds):
        t0 = time.monotonic()
        last_hb = last_tel = last_step = t0 - 10
        while time.monotonic() - t0 < seconds:
            now = time.monotonic()
            if now - last_hb >= 1.0:
                self.send_heartbeat()
                last_hb = now
            if now - last_tel >= 0.05:
                self.send_telemetry(now - t0)
                last_tel = now
            if now - last_step >= 0.01:
                self.step(now - last_step if last_step > t0 - 5 else 0.01)
                last_step = now
            msg = self.m.recv_match(blocking=True, timeout=0.005)
            if msg is None:
                continue
            t = msg.get_type()
            if t == "BAD_DATA":
                self.bad += 1
                continue
            if t == "HEARTBEAT":
                if self.signed:
                    self.signed_seen = getattr(self, "signed_seen", 0) + (1 if msg._signed else 0)
                self.gateway_heartbeats.append(now)
                self.gateway_hb = msg
                if not self.garbage_sent:
                    self.send_garbage()
            elif t in ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED"):
                self.last_setpoint = now
                self.setpoint_times.append((now, self.offboard()))
                self.setpoint_types.add(t)
                if t == "SET_ATTITUDE_TARGET":
                    self.last_thrust = msg.thrust
            elif t == "VISION_POSITION_ESTIMATE":
                self.vision += 1
            elif t == "COMMAND_LONG":
                self.on_command(msg, now)
            if self.landed_after_land and now - self.last_setpoint > 1.0:
                # The flight is over: landed, disarmed, and the stream stopped.
                time.sleep(0.5)
                break
        return time.monotonic() - t0


def main():
    port = int(sys.argv[1])
    kind = sys.argv[2]
    refuse_arm = "--refuse-arm" in sys.argv
    seconds = 40.0
    if "--seconds" in sys.argv:
        seconds = float(sys.argv[sys.argv.index("--seconds") + 1])
    key = None
    if "--sign" in sys.argv:
        key = bytes.fromhex(sys.argv[sys.argv.index("--sign") + 1])
    ap = Autopilot(port, kind, refuse_arm, key)
    elapsed = ap.run(seconds)

    hb = ap.gateway_hb
    check(hb is not None, "gateway heartbeat received")
    if hb is not None:
        check(hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER, "gateway is an onboard controller (type %d)" % hb.type)
        check(hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID, "gateway is not an autopilot")
        span = ap.gateway_heartbeats[-1] - ap.gateway_heartbeats[0]
        rate = (len(ap.gateway_heartbeats) - 1) / span if span > 0 else 0
        check(0.8 <= rate <= 1.2, "gateway heartbeat at %.2f Hz" % rate)
    if ap.signed:
        check(getattr(ap, "signed_seen", 0) == len(ap.gateway_heartbeats) > 0,
              "every gateway heartbeat was signed (%d)" % getattr(ap, "signed_seen", 0))
    check(ap.garbage_sent, "garbage and a corrupted frame sent to the gateway")
    seq = [c for c in ap.commands if c not in ("INTERVAL", "REQUEST_HEARTBEAT")]
    # Asked for until found (every 200 ms), then never again.
    check(ap.commands.count("REQUEST_HEARTBEAT") <= 3, "heartbeat requested %d times" % ap.commands.count("REQUEST_HEARTBEAT"))
    check(ap.commands.count("INTERVAL") >= 6, "message intervals requested (%d)" % ap.commands.count("INTERVAL"))

    rate = 0.0
    if refuse_arm:
        check(seq == ["ARM"], "after the refused ARM nothing else was asked: %s" % seq)
        check(not ap.setpoint_times, "no setpoints without a controller")
    else:
        if kind == "px4":
            check(seq == ["ARM", "TAKEOFF", "OFFBOARD", "LAND"], "PX4 sequence %s" % seq)
        else:
            check(seq == ["GUIDED", "ARM", "TAKEOFF", "GUIDED_NOGPS", "LAND"], "ArduPilot sequence %s" % seq)
        off = [t for t, o in ap.setpoint_times if o]
        if len(off) > 1:
            rate = (len(off) - 1) / (off[-1] - off[0])
            gaps = [b - a for a, b in zip(off, off[1:])]
            check(rate >= 20.0, "setpoint stream in %s at %.1f Hz (>= 20)" % ("OFFBOARD" if kind == "px4" else "GUIDED_NOGPS", rate))
            check(max(gaps) < 0.1, "longest setpoint gap %.0f ms" % (1000 * max(gaps)))
        else:
            check(False, "setpoints while in offboard control")
        first_sp = ap.setpoint_times[0][0] if ap.setpoint_times else None
        check(first_sp is not None, "setpoints received")
        check(ap.landed_after_land, "landed and disarmed")
        check(ap.setpoint_types == {"SET_ATTITUDE_TARGET"}, "attitude setpoints: %s" % sorted(ap.setpoint_types))
        if kind == "px4":
            check(ap.takeoff_param7 == 102.0, "PX4 take-off to 102 m AMSL = 2 m above the origin (param7 %.2f)" % ap.takeoff_param7)
        if kind == "ardupilot":
            check(ap.takeoff_param7 == 2.0, "ArduPilot take-off to 2.0 m above home (param7 %.2f)" % ap.takeoff_param7)
        check(ap.vision > 0, "VISION_POSITION_ESTIMATE received (%d)" % ap.vision)

    summary = {
        "kind": kind,
        "elapsed_s": round(elapsed, 2),
        "commands": seq,
        "setpoints": len(ap.setpoint_times),
        "offboard_setpoint_hz": round(rate, 2),
        "gateway_heartbeats": len(ap.gateway_heartbeats),
        "failures": failures,
    }
    print("summary: " + json.dumps(summary), flush=True)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
