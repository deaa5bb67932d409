"""`python -m devtools.rover_emulator`: run the rosbridge emulator (see cli.main)."""

import sys

from devtools.rover_emulator.cli import main

sys.exit(main())
