import sys

from footprobe.cli import main

sys.exit(main())
