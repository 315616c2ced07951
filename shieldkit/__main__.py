"""``python -m shieldkit`` runs the ``shieldkit`` command."""

import sys

from shieldkit.cli import main

sys.exit(main())
