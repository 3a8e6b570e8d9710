"""Child process of the dropped-link test: servo against the fake, print READY, keep servoing until the drop is seen.

Run as ``python -m tests.integration.rtde_drop_child HOST``. Prints ``RESULT {json}`` at the end: the error's
one-line message and whether any stop went out (ur_rtde prints its own lines, e.g. "Reconnecting...", around it).
It runs apart from pytest because ur_rtde 1.6.5 can crash the process (SIGSEGV) when a command races its own
reconnect after the link dropped; follow's loop process isolates that.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from follow.errors import FollowError
from follow.profile import RobotConfig
from follow.robots.rtde import open_rtde


def main(host: str) -> None:
    robot = open_rtde(RobotConfig(type="rtde", host=f"rtde://{host}", rtde_data_timeout_s=0.05))
    error = ""
    try:
        target = robot.state().q_rad + 0.05
        for _ in range(50):
            robot.command(target)
            robot.wait_cycle()
        print("READY", flush=True)
        for _ in range(2000):
            robot.command(target)
            robot.wait_cycle()
    except FollowError as exc:
        error = exc.one_line()
    finally:
        robot.stop()
        robot.close()
    print("RESULT", json.dumps({"error": error, "stop_sent": robot.stop_sent_s is not None,
                      "finite_state": bool(np.all(np.isfinite(robot.state().q_rad)))}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
