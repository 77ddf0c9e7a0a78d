"""Units of the puck protocol (docs/puck-protocol.md §7, §9.2): safety-module velocities in Q4.12 m/s.

Positions travel as encoder counts (CTS per motor revolution) and torques as puck units (IPNM per N·m of
motor torque); the per-arm conversions between those and joint angles and torques are the arm's
transmission (:mod:`wamrt.arm.transmission`).
"""

from __future__ import annotations

# Safety-module velocities: m/s in Q4.12 fixed point (§9.2).
Q412 = 4096


def velocity_to_q412(v: float) -> int:
    return round(v * Q412)


def q412_to_velocity(value: int) -> float:
    return value / Q412
