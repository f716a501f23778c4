"""`python -m mobile_arm.cli`."""

import sys

from mobile_arm.cli import main

sys.exit(main())
