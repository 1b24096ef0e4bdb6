"""Start-up time of the command line: ``hypodyn --help``, ``hypodyn --version`` and a bare
``python -c pass`` for reference, each run ``--repeat`` times in a fresh process.

Prints the median and the spread of the wall times (the machine is shared: compare medians
measured in one run). The target is under 0.5 s for ``--help`` and ``--version``: the CLI
imports the numerical and service stacks inside the commands that use them
(``tests/test_architecture.py`` checks which modules importing the CLI loads).

    python benchmarks/startup.py [--repeat 15]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time

#: What is timed: label → argv.
COMMANDS = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "hypodyn --version": ["hypodyn", "--version"],
    "hypodyn --help": ["hypodyn", "--help"],
}


def wall_times(argv: list[str], repeat: int) -> list[float]:
    """Wall time of ``repeat`` runs of ``argv`` after one warm-up run (bytecode caches), s."""
    subprocess.run(argv, capture_output=True, check=True)
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, capture_output=True, check=True)
        out.append(time.perf_counter() - t0)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15, help="runs per command")
    args = parser.parse_args()
    if shutil.which("hypodyn") is None:
        sys.exit("hypodyn is not on PATH: python -m pip install -e .")
    print(f"{'command':<20} {'median s':>9} {'min s':>7} {'max s':>7}  (n = {args.repeat})")
    for label, argv in COMMANDS.items():
        t = wall_times(argv, args.repeat)
        print(f"{label:<20} {statistics.median(t):>9.3f} {min(t):>7.3f} {max(t):>7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
