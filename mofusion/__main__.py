import sys

from mofusion.cli.main import main

sys.exit(main())
