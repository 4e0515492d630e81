"""The benchmark of record; the same as `bitshox bench` (see bitshox_ti/bench.py and docs/benchmarks.md).

    python scripts/bench.py                                   # everything: ~10 minutes on 2 cores
    python scripts/bench.py --sizes 1000,100000 --threads all --skip recording --out bench.json
"""

import sys

from bitshox_ti.commands.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
