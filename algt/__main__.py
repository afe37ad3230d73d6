import sys

from algt.cli import main

sys.exit(main())
