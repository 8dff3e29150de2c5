"""`python -m stair_grasp.perception`: run the perception service."""

import sys

from stair_grasp.perception.service import main

sys.exit(main())
