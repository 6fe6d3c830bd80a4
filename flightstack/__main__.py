"""``python -m flightstack``: the ``flightstack`` command line."""

import sys

from flightstack.app.cli import main

if __name__ == "__main__":
    sys.exit(main())
