"""The UR controller's mode and state codes, as RTDE reports them (``robot_mode``, ``safety_mode``,
``runtime_state``), with their names: the one table for the ``rtde`` backend's messages and the CLI's live panel.

From Universal Robots' "Real-Time Data Exchange (RTDE) Guide" (the output fields ``robot_mode``, ``safety_mode``,
``runtime_state``); the names are those of the pendant, in lower case.
"""

from __future__ import annotations

ROBOT_MODE_NAMES: dict[int, str] = {
    -1: "no controller", 0: "disconnected", 1: "confirm safety", 2: "booting", 3: "power off", 4: "power on",
    5: "idle", 6: "backdrive", 7: "running", 8: "updating firmware",
}
SAFETY_MODE_NAMES: dict[int, str] = {
    1: "normal", 2: "reduced", 3: "protective stop", 4: "recovery", 5: "safeguard stop",
    6: "system emergency stop", 7: "robot emergency stop", 8: "violation", 9: "fault", 10: "validate joint id",
    11: "undefined", 12: "automatic mode safeguard stop", 13: "three-position enabling stop",
}
RUNTIME_STATE_NAMES: dict[int, str] = {0: "stopping", 1: "stopped", 2: "playing", 3: "pausing", 4: "paused",
                                       5: "resuming"}

ROBOT_MODE_RUNNING = 7  # powered on, brakes released: ready to move
SAFETY_PROTECTIVE_STOP = 3
SAFETY_OK = (1, 2)  # normal, reduced: the arm may move
ESTOP_MODES = (6, 7)  # system, robot emergency stop
RUNTIME_PLAYING = 2  # the control script runs

