#!/usr/bin/env python3
"""Fig. 7 of the paper: localization error against the number of moves combined (noise-free).

    python tools/fig7_moves.py [--runs 1000] [--max-moves 6] [--quick] [--out out/]
"""

import sys

from rfcompass.experiments.fig78 import main

if __name__ == "__main__":
    sys.exit(main(which="fig7"))
