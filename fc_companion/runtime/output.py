"""Offboard output: the controller's command (paper frame, SI) as the MAVLink setpoint of the output
mode, with thrust normalised to 0..1 through the hover thrust.

* ``attitude``: SET_ATTITUDE_TARGET, quaternion NED→FRD (the command's ``attitude_q`` when the
  controller gives one, built from the thrust vector and the yaw reference; else its Euler angles),
  body rates ignored, thrust;
* ``rates``: SET_ATTITUDE_TARGET with ATTITUDE_IGNORE, body rates FRD, thrust;
* ``torque``: SET_ACTUATOR_CONTROL_TARGET group 0, τ/τ_max per axis (FRD) and thrust (bundled sim);
* ``position``: SET_POSITION_TARGET_LOCAL_NED, the reference's position and velocity (the
  autopilot's own position controller flies them: the baseline the companion is measured against).

A ``None`` command is the level-hover setpoint (current yaw, hover thrust; position mode: hold the
reference or the held position).
"""
from __future__ import annotations

from fc_common.frames import euler_to_quat, paper_to_ned, quat_paper_to_ned

from ..datatypes import Command, Reference, VehicleState

TYPE_MASK_ATTITUDE = 0b0000_0111        # body rates ignored: attitude + thrust
TYPE_MASK_RATES = 0b1000_0000           # ATTITUDE_IGNORE: body rates + thrust
# SET_POSITION_TARGET_LOCAL_NED: position + velocity + yaw; acceleration (64|128|256) and yaw rate
# (2048) ignored
TYPE_MASK_POS_VEL_YAW = 64 | 128 | 256 | 2048
MAV_FRAME_LOCAL_NED = 1


def _clip1(x: float) -> float:
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


class Output:
    def __init__(self, link, mode: str, mass_kg: float, gravity_m_s2: float, hover_thrust: float,
                 torque_max_nm: tuple[float, float, float]):
        self.link = link
        self.mode = mode
        self.mg = mass_kg * gravity_m_s2
        self.hover_thrust = hover_thrust
        self.torque_max = tuple(torque_max_nm)

    def thrust_norm(self, thrust_n: float) -> tuple[float, bool]:
        """Newtons → 0..1 (hover thrust ↔ m·g, linear, as PX4 MPC_THR_HOVER / ArduPilot
        MOT_THST_HOVER); (value, clipped)."""
        x = thrust_n / self.mg * self.hover_thrust
        if x > 1.0:
            return 1.0, True
        if x < 0.0:
            return 0.0, True
        return x, False

    def send(self, cmd: Command | None, state: VehicleState, stamp_ms: int, target: tuple[int, int],
             ref: Reference | None = None, thrust: float | None = None) -> bool:
        """One setpoint, stamped ``stamp_ms`` (the lockstep echo). ``thrust`` is the normalised
        thrust of ``cmd`` (computed once per tick by the caller)."""
        link, mode = self.link, self.mode
        ts, tc = target
        if mode == "position":
            return self._position(stamp_ms, ts, tc, ref, state)
        if cmd is None:
            # a level setpoint: at the hover thrust, or at the caller's (idle on the ground and while
            # the motors spool up: the daemon's mission.idle_thrust; ignoring it lifted ArduPilot off
            # level and uncontrolled for the last second of its spool-up, 1.8 m downwind in 5 m/s)
            thrust = self.hover_thrust if thrust is None else thrust
            if mode == "torque":
                return link.send_actuator_controls(stamp_ms * 1000, ts, tc, (0.0, 0.0, 0.0, thrust, 0.0, 0.0, 0.0, 0.0))
            if mode == "rates":
                return link.send_attitude_target(stamp_ms, ts, tc, TYPE_MASK_RATES, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0,
                                                 0.0, thrust)
            q = quat_paper_to_ned(euler_to_quat(0.0, 0.0, state.euler_rad[2]))
            return link.send_attitude_target(stamp_ms, ts, tc, TYPE_MASK_ATTITUDE, q, 0.0, 0.0, 0.0, thrust)
        if thrust is None:
            thrust = self.thrust_norm(cmd.thrust_n)[0]
        if mode == "attitude":
            qp = getattr(cmd, "attitude_q", None)
            q = quat_paper_to_ned(qp if qp is not None else euler_to_quat(*cmd.attitude_rad))
            return link.send_attitude_target(stamp_ms, ts, tc, TYPE_MASK_ATTITUDE, q, 0.0, 0.0, 0.0, thrust)
        if mode == "rates":
            p, q_, r = cmd.body_rate_rad_s          # FLU → FRD
            return link.send_attitude_target(stamp_ms, ts, tc, TYPE_MASK_RATES, (1.0, 0.0, 0.0, 0.0), p, -q_, -r,
                                             thrust)
        tx, ty, tz = cmd.torque_nm                   # FLU → FRD, normalised by the torque at ±1
        tm = self.torque_max
        return link.send_actuator_controls(stamp_ms * 1000, ts, tc, (_clip1(tx / tm[0]), _clip1(-ty / tm[1]),
                                                                    _clip1(-tz / tm[2]), thrust, 0.0, 0.0, 0.0, 0.0))

    def _position(self, stamp_ms: int, ts: int, tc: int, ref: Reference | None, state: VehicleState) -> bool:
        if ref is None:             # hold where the vehicle is
            pos, vel, yaw = state.pos_m, (0.0, 0.0, 0.0), state.euler_rad[2]
        else:
            pos, vel, yaw = ref.pos_m, ref.vel_m_s, ref.yaw_rad
        n = paper_to_ned(pos)
        v = paper_to_ned(vel)
        msg = self.link.mav.set_position_target_local_ned_encode(
            stamp_ms & 0xFFFFFFFF, ts, tc, MAV_FRAME_LOCAL_NED, TYPE_MASK_POS_VEL_YAW, n[0], n[1], n[2],
            v[0], v[1], v[2], 0.0, 0.0, 0.0, -yaw, 0.0)
        return self.link.send(msg)
