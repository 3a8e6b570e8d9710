"""``python -m tests.fake_ur --host 127.0.0.X [--faults KIND[=ARG]@T ...]``: run the fake UR controller.

Prints ``READY <host>`` on stdout once every port listens; exits on SIGTERM/SIGINT or a ``shutdown`` request on
the control port, writing the event log (``--log``).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
from pathlib import Path
from types import FrameType

from tests.fake_ur.server import CONTROL_PORT, FakeController, Options, parse_fault


def main(argv: list[str] | None = None) -> int:
    """Run the fake controller until stopped."""
    ap = argparse.ArgumentParser(prog="python -m tests.fake_ur", description=__doc__)
    ap.add_argument("--host", default="127.0.0.2", help="loopback address to serve on")
    ap.add_argument("--version", default="5.11.1.108318", help="controller version major.minor.bugfix.build")
    ap.add_argument("--remote-control", choices=("on", "off"), default="on")
    ap.add_argument("--registers-in-use", action="store_true", help="a fieldbus adapter holds the input registers")
    ap.add_argument("--protective-stop", action="store_true", help="start in protective stop")
    ap.add_argument("--plant-hz", type=float, default=None, help="default: 500 (major ≥ 5), 125 (CB3)")
    ap.add_argument("--control-port", type=int, default=CONTROL_PORT)
    ap.add_argument("--log", type=Path, help="write the event log (JSON) here on exit")
    ap.add_argument("--script-out", type=Path, help="write the last uploaded URScript here")
    ap.add_argument("--faults", nargs="*", default=[], metavar="KIND[=ARG]@T",
                    help="drop|protective_stop|estop|stop_program|delay=S|stall, T s after the first servoJ")
    ap.add_argument("--servo-delay-s", type=float, default=0.005,
                    help="servoJ transport delay inside the controller before its lookahead/gain law, s")
    ap.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO for the plant thread")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="fake_ur %(message)s")
    parts = [int(x) for x in args.version.split(".")] + [0, 0, 0]
    opt = Options(host=args.host, version=(parts[0], parts[1], parts[2], parts[3]),
                  remote_control=args.remote_control == "on", registers_in_use=args.registers_in_use,
                  protective_stop=args.protective_stop, plant_hz=args.plant_hz or (500.0 if parts[0] >= 5 else 125.0),
                  control_port=args.control_port,
                  log_path=args.log, script_path=args.script_out, faults=[parse_fault(f) for f in args.faults],
                  realtime=not args.no_realtime, servo_delay_s=args.servo_delay_s)
    ctl = FakeController(opt)

    def on_signal(signum: int, frame: FrameType | None) -> None:
        ctl.shutdown()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    ctl.start()
    if opt.realtime:  # a controller does not pause: no collection over the start-up heap, no page reclaimed
        import ctypes
        import ctypes.util
        import gc

        gc.collect()
        gc.freeze()
        with contextlib.suppress(OSError, AttributeError, TypeError):
            ctypes.CDLL(ctypes.util.find_library("c")).mlockall(1)  # MCL_CURRENT
    print(f"READY {args.host}", flush=True)
    ctl.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
