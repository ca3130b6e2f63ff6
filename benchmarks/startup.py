"""Start-up of the command line: ``ase-bubbles --version``, ``--help``, ``sweep --help`` against
``ase --version``, each run ``--repeat`` times (interleaved) under ``/usr/bin/time``.

    python benchmarks/startup.py [--repeat 5] [--path CHECKOUT]

Prints a Markdown table of the median wall time and the median CPU time (user + sys, what the
load does not inflate) with the load average before and after (results: docs/performance.md,
"Start-up of the command line").  The commands are the ones beside this interpreter, on the
package of this script's checkout (or of ``--path``, e.g. an older checkout to compare).
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import machine

COMMANDS = (("ase", "--version"), ("ase-bubbles", "--version"), ("ase-bubbles", "--help"),
            ("ase-bubbles", "sweep", "--help"))


def timed(command, env):
    """(wall, user + sys) seconds of one run of ``command`` under /usr/bin/time."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as out:
        subprocess.run(["/usr/bin/time", "-o", out.name, "-f", "%e %U %S", *command], env=env, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall, user, system = map(float, out.read().split()[-3:])
    return wall, user + system


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--path", default=str(Path(__file__).resolve().parents[1]),
                        help="checkout whose ase_bubbles is timed (PYTHONPATH)")
    args = parser.parse_args()
    bindir = Path(sys.executable).parent
    env = {**os.environ, "PYTHONPATH": args.path}
    load = os.getloadavg()[0]
    runs = {command: [] for command in COMMANDS}
    for _ in range(args.repeat):
        for command in COMMANDS:
            runs[command].append(timed([str(bindir / command[0]), *command[1:]], env))
    print(machine())
    print(f"load average {load:.2f} before, {os.getloadavg()[0]:.2f} after; {args.repeat} runs each\n")
    print("| command | wall (median) | CPU user + sys (median) | wall, every run |")
    print("|---|---:|---:|---|")
    for command, times in runs.items():
        walls = [w for w, _ in times]
        print(f"| `{' '.join(command)}` | {statistics.median(walls):.2f} s | "
              f"{statistics.median(c for _, c in times):.2f} s | {', '.join(f'{w:.2f}' for w in walls)} |")


if __name__ == "__main__":
    main()
