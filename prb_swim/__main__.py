import sys

from prb_swim.cli.main import main

sys.exit(main())
