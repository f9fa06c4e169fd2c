#!/usr/bin/env python3
"""Fig. 8 of the paper: localization error with 10 % of the comparisons flipped (CDFs).

    python tools/fig8_outliers.py [--runs 1000] [--moves 3] [--quick] [--out out/]
"""

import sys

from rfcompass.experiments.fig78 import main

if __name__ == "__main__":
    sys.exit(main(which="fig8"))
