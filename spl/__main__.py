import sys

from spl.app.cli import main

sys.exit(main())
