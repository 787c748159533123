import sys

from torsionkit.cli import main

sys.exit(main())
