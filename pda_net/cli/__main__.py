import sys

from pda_net.cli import main

sys.exit(main())
