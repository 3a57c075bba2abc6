import sys

from spl.cli import main

sys.exit(main())
