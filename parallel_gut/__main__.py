import sys

from parallel_gut.cli import main

sys.exit(main())
