"""python -m bitshox_ti.commands.cli"""

import sys

from .main import main

sys.exit(main())
