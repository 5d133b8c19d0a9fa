import sys

from camp_warp.cli import main

sys.exit(main())
