"""``python -m mcaframe ...``: the same as the ``mcaframe`` command."""
import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
