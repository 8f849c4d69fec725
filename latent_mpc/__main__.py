"""``python -m latent_mpc``."""

import sys

from latent_mpc.cli import main

sys.exit(main())
