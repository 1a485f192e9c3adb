"""``python -m flpee_opt.dashboard RECORDS_DIR [--port P] [--engine MODEL] [--replay RECORD]``."""

import argparse
import sys

from .command import dashboard_command


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m flpee_opt.dashboard")
    ap.add_argument("records_dir", nargs="?")
    ap.add_argument("--port", type=int, default=5006)
    ap.add_argument("--engine")
    ap.add_argument("--replay")
    ap.add_argument("--speed", type=float, default=1.0)
    a = ap.parse_args(argv)
    return dashboard_command(a.records_dir, a.port, a.engine, a.replay, speed=a.speed)


if __name__ == "__main__":
    sys.exit(main())
