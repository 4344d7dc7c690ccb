"""``python -m factorasm``: the command line (:mod:`factorasm.cli`)."""

import sys

from factorasm.cli import main

if __name__ == "__main__":
    sys.exit(main())
