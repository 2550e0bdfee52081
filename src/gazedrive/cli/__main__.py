import sys

from gazedrive.cli import main

sys.exit(main())
