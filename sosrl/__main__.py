"""``python -m sosrl`` runs the command line."""

import sys

from sosrl.cli import main

sys.exit(main())
