"""python -m uwarm_tools.report: the report's command line."""

import sys

from .cli import main

sys.exit(main())
