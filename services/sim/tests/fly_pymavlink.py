#!/usr/bin/env python3
"""Fly the simulated PX4 autopilot with pymavlink, as a ground tool would.

usage: fly_pymavlink.py PORT      (the autopilot listens on udpin:127.0.0.1:PORT)

Exit code 0 when every step passed; otherwise the failing check is printed and it exits 1.
"""
import os
import sys
import time

os.environ["MAVLINK20"] = "1"  # speak MAVLink 2 from the first packet
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink
PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 4, 6
PX4_SUB_LOITER, PX4_SUB_LAND = 3, 6
MODE_FLAG_CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class Fail(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Fail(what)
    print("ok:", what, flush=True)


class Gcs:
    def __init__(self, port):
        self.m = mavutil.mavlink_connection(
            "udpout:127.0.0.1:%d" % port, source_system=255, source_component=190
        )
        self.last_hb_sent = 0.0
        self.last_sp_sent = 0.0
        self.setpoint = None  # (x, y, z, yaw) streamed at 20 Hz while set
        self.hb = None  # last autopilot HEARTBEAT
        self.texts = []
        self.latest = {}
        self.counts = {}

    def custom(self):
        cm = self.hb.custom_mode
        return (cm >> 16) & 0xFF, (cm >> 24) & 0xFF

    def armed(self):
        return bool(self.hb.base_mode & ARMED)

    def send_setpoint(self):
        x, y, z, yaw = self.setpoint
        mask = (
            mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )
        self.m.mav.set_position_target_local_ned_send(
            int(time.monotonic() * 1000) & 0xFFFFFFFF, 1, 1,
            mavlink.MAV_FRAME_LOCAL_NED, mask, x, y, z, 0, 0, 0, 0, 0, 0, yaw, 0,
        )

    def pump(self, seconds, until=None):
        """Receive for up to `seconds`, keeping heartbeats (1 Hz) and setpoints (20 Hz) going.
        Returns the first message for which until(msg) is true, or None on timeout."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = time.monotonic()
            if now - self.last_hb_sent >= 1.0:
                self.m.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                self.last_hb_sent = now
            if self.setpoint is not None and now - self.last_sp_sent >= 0.05:
                self.send_setpoint()
                self.last_sp_sent = now
            msg = self.m.recv_match(blocking=True, timeout=0.01)
            if msg is None:
                continue
            t = msg.get_type()
            if t == "BAD_DATA":
                continue
            if msg.get_srcSystem() != 1:
                continue
            self.counts[t] = self.counts.get(t, 0) + 1
            self.latest[t] = msg
            if t == "HEARTBEAT":
                self.hb = msg
            elif t == "STATUSTEXT":
                self.texts.append(msg.text)
                print("  autopilot says:", msg.text, flush=True)
            if until is not None and until(msg):
                return msg
        return None

    def command(self, cmd, *params):
        p = list(params) + [0] * (7 - len(params))
        self.m.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = self.pump(3.0, lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd)
        if ack is None:
            raise Fail("no COMMAND_ACK for command %d" % cmd)
        return ack.result

    def set_mode(self, main, sub):
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, MODE_FLAG_CUSTOM, main, sub)

    def rate(self, name, seconds):
        self.pump(0.3)  # let a changed rate settle
        c0 = self.counts.get(name, 0)
        t0 = time.monotonic()
        self.pump(seconds)
        return (self.counts.get(name, 0) - c0) / (time.monotonic() - t0)

    def wait_for(self, name, cond, seconds, what):
        m = self.pump(seconds, lambda m: m.get_type() == name and cond(m))
        if m is None:
            last = self.latest.get(name)
            raise Fail("%s (timeout %.0f s; last %s: %s)" % (what, seconds, name, last))
        print("ok:", what, flush=True)
        return m


def fly(port):
    g = Gcs(port)
    hb = g.pump(15.0, lambda m: m.get_type() == "HEARTBEAT")
    check(hb is not None, "autopilot heartbeat received")
    check(hb.autopilot == mavlink.MAV_AUTOPILOT_PX4, "autopilot is PX4")
    check(hb.type == mavlink.MAV_TYPE_QUADROTOR, "vehicle is a quadrotor")
    check(hb.base_mode & MODE_FLAG_CUSTOM, "custom mode flag set")
    check(not g.armed(), "starts disarmed")

    # Garbage and a corrupted frame must be counted and ignored (the Rust side checks the count).
    g.m.write(b"\x00\x01garbage that is not mavlink\xff\xfe")
    frame = bytearray(g.m.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, 0, 0, 0, 0).pack(g.m.mav))
    frame[-1] ^= 0x5A
    g.m.write(bytes(frame))

    result = g.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 100000)
    check(result == mavlink.MAV_RESULT_ACCEPTED, "SET_MESSAGE_INTERVAL ATTITUDE 10 Hz accepted")
    r = g.rate("ATTITUDE", 3.0)
    check(8.0 <= r <= 12.0, "ATTITUDE at %.1f Hz (10 Hz requested)" % r)
    for name, hz in (("LOCAL_POSITION_NED", 30.0), ("HIGHRES_IMU", 50.0), ("DISTANCE_SENSOR", 20.0)):
        r = g.rate(name, 2.0)
        check(0.7 * hz <= r <= 1.3 * hz, "%s at default %.1f Hz (%.0f Hz nominal)" % (name, r, hz))

    result = g.set_mode(PX4_MAIN_OFFBOARD, 0)
    check(result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "OFFBOARD refused before setpoints stream")

    result = g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    check(result == mavlink.MAV_RESULT_ACCEPTED, "arm accepted")
    g.wait_for("HEARTBEAT", lambda m: m.base_mode & ARMED, 3.0, "heartbeat shows armed")

    g.setpoint = (0.0, 0.0, -2.0, 0.0)
    g.pump(1.0)
    result = g.set_mode(PX4_MAIN_OFFBOARD, 0)
    check(result == mavlink.MAV_RESULT_ACCEPTED, "OFFBOARD accepted while setpoints stream")
    g.wait_for("HEARTBEAT", lambda m: (m.custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD, 3.0,
               "heartbeat custom mode is OFFBOARD")

    g.wait_for("LOCAL_POSITION_NED", lambda m: abs(m.z + 2.0) < 0.1 and abs(m.vz) < 0.1, 20.0,
               "climbed to 2 m in OFFBOARD")
    g.pump(2.0)
    lp = g.latest["LOCAL_POSITION_NED"]
    check(abs(lp.z + 2.0) < 0.05 and abs(lp.x) < 0.1 and abs(lp.y) < 0.1,
          "holding (0, 0, -2): (%.3f, %.3f, %.3f)" % (lp.x, lp.y, lp.z))

    ds = g.latest["DISTANCE_SENSOR"]
    check(ds.type == mavlink.MAV_DISTANCE_SENSOR_ULTRASOUND, "DISTANCE_SENSOR is ultrasonic")
    check(ds.orientation == mavlink.MAV_SENSOR_ROTATION_PITCH_270, "DISTANCE_SENSOR faces down")
    check(ds.min_distance < 200 < ds.max_distance, "range limits %d..%d cm" % (ds.min_distance, ds.max_distance))
    check(abs(ds.current_distance - 200) <= 10, "sonar reads %d cm at 2 m" % ds.current_distance)
    imu = g.latest["HIGHRES_IMU"]
    check(abs(imu.zacc + 9.81) < 0.5, "accelerometer z %.2f m/s^2 (-g in hover)" % imu.zacc)
    check(abs(imu.xgyro) < 0.1 and abs(imu.ygyro) < 0.1, "gyro near zero in hover")
    check(abs(imu.pressure_alt - 2.0) < 1.0, "baro pressure altitude %.2f m" % imu.pressure_alt)
    check(1000.0 < imu.abs_pressure < 1020.0, "baro pressure %.1f hPa" % imu.abs_pressure)
    ss = g.latest["SYS_STATUS"]
    check(9.0 < ss.voltage_battery / 1000.0 < 12.7, "battery %.2f V" % (ss.voltage_battery / 1000.0))
    check(ss.current_battery > 500, "battery current %.1f A in hover" % (ss.current_battery / 100.0))
    check(0 < ss.battery_remaining <= 100, "battery %d %% remaining" % ss.battery_remaining)
    check(ss.errors_comm >= 2, "malformed packets counted in SYS_STATUS.errors_comm: %d" % ss.errors_comm)
    es = g.latest["EXTENDED_SYS_STATE"]
    check(es.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR, "landed state IN_AIR")

    g.setpoint = None
    t0 = time.monotonic()
    g.wait_for("HEARTBEAT", lambda m: (m.custom_mode >> 16) & 0xFF != PX4_MAIN_OFFBOARD, 3.0,
               "left OFFBOARD when setpoints stopped")
    main, sub = g.custom()
    check((main, sub) == (PX4_MAIN_AUTO, PX4_SUB_LOITER),
          "now AUTO.LOITER (hold) after %.2f s" % (time.monotonic() - t0))
    g.pump(2.0)
    lp = g.latest["LOCAL_POSITION_NED"]
    check(abs(lp.z + 2.0) < 0.2, "holding altitude after offboard loss: z %.2f" % lp.z)

    result = g.command(mavlink.MAV_CMD_NAV_LAND)
    check(result == mavlink.MAV_RESULT_ACCEPTED, "land accepted")
    g.wait_for("HEARTBEAT", lambda m: (m.custom_mode >> 16) & 0xFF == PX4_MAIN_AUTO
               and (m.custom_mode >> 24) & 0xFF == PX4_SUB_LAND, 3.0, "heartbeat shows AUTO.LAND")
    g.wait_for("EXTENDED_SYS_STATE", lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
               20.0, "landed (EXTENDED_SYS_STATE ON_GROUND)")
    g.wait_for("HEARTBEAT", lambda m: not (m.base_mode & ARMED), 5.0, "disarmed after landing")
    lp = g.latest["LOCAL_POSITION_NED"]
    check(abs(lp.z) < 0.05, "on the ground: z %.3f" % lp.z)
    ss2 = g.pump(2.0, lambda m: m.get_type() == "SYS_STATUS")
    check(ss2 is not None and ss2.current_battery < ss.current_battery,
          "current falls when disarmed (%.1f A)" % (ss2.current_battery / 100.0))
    print("flight complete; messages received:", dict(sorted(g.counts.items())), flush=True)


if __name__ == "__main__":
    try:
        fly(int(sys.argv[1]))
    except Fail as e:
        print("FAILED:", e, flush=True)
        sys.exit(1)
