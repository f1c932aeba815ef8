import sys

from depthcast.cli import main

sys.exit(main())
