import sys

from vdsl.cli.main import main

sys.exit(main())
