import sys

from hemob_mj.apps.cli import main

sys.exit(main())
