"""``python -m ttbtf_app.gui`` runs the desktop application."""

import sys

from . import main

sys.exit(main())
