"""``python -m warp_sro``: the ``warp-sro`` command line."""

import sys

from warp_sro.cli import main

if __name__ == "__main__":
    sys.exit(main())
