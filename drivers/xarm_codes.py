"""uFactory xArm controller error and warning codes, by name (from the xArm
user manual's error-code table), and the SDK's API return codes."""

from __future__ import annotations

ERRORS: dict[int, str] = {
    1: "C1 emergency stop button pressed",
    2: "C2 emergency IO triggered",
    3: "C3 three-state switch emergency stop",
    10: "C10 servo motor error",
    11: "C11 servo motor 1 error",
    12: "C12 servo motor 2 error",
    13: "C13 servo motor 3 error",
    14: "C14 servo motor 4 error",
    15: "C15 servo motor 5 error",
    16: "C16 servo motor 6 error",
    17: "C17 servo motor 7 error",
    19: "C19 end module communication error",
    21: "C21 kinematic error",
    22: "C22 self-collision",
    23: "C23 joint angle exceeds the limit",
    24: "C24 speed exceeds the limit",
    25: "C25 planning error",
    26: "C26 linux RT error",
    27: "C27 command reply error",
    29: "C29 other errors",
    30: "C30 feedback speed exceeds the limit",
    31: "C31 collision caused abnormal current",
    32: "C32 three-point drawing circle calculation error",
    33: "C33 controller IO error",
    35: "C35 safety boundary limit",
    36: "C36 joint or TCP speed limit exceeded in reduced mode",
    38: "C38 joint angle exceeds the reduced-mode limit",
    60: "C60 linear speed exceeds the limit",
}

WARNINGS: dict[int, str] = {
    11: "W11 command buffer full",
    12: "W12 command parameter error",
    13: "W13 unknown command",
    14: "W14 command has no solution",
}

# xarm.x3.code.APIState values the driver acts on
NOT_CONNECTED, NOT_READY, HAS_ERROR, HAS_WARN, STATE_NOT_READY = -1, -2, 1, 2, 9

# controller states (XArmAPI.state)
IN_MOTION, SLEEPING, SUSPENDED, STOPPED = 1, 2, 3, 4
READY_STATES = (IN_MOTION, SLEEPING)

SERVO_MODE, ONLINE_TRAJECTORY_MODE = 1, 6


def error_name(code: int) -> str:
    return ERRORS.get(code, f"C{code} controller error")


def warning_name(code: int) -> str:
    return WARNINGS.get(code, f"W{code} controller warning")
