"""`python -m gazedrive.cli`: the same command as `gazedrive`."""

import sys

from gazedrive.cli import main

sys.exit(main())
