"""``python -m bblab`` runs the CLI."""
import sys

from bblab.cli import main

sys.exit(main())
