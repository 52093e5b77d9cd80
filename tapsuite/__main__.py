"""``python -m tapsuite`` = the ``tapsuite`` command."""

import sys

from tapsuite.cli import main

sys.exit(main())
