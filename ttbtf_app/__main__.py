"""``python -m ttbtf_app``: the ``ttbtf`` command line."""

import sys

from .cli import main

sys.exit(main())
