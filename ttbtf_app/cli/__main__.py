"""``python -m ttbtf_app.cli``: the ``ttbtf`` command line."""

import sys

from .run import main

sys.exit(main())
