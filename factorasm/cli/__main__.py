"""``python -m factorasm.cli``: the command line."""

import sys

from factorasm.cli import main

if __name__ == "__main__":
    sys.exit(main())
