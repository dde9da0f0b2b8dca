"""``python -m rig.campaign``: the command line is `rig.campaign.command`."""

import sys

from rig import cli
from rig.campaign.command import PROG, main

if __name__ == "__main__":
    sys.exit(cli.run_main(PROG, main, None))
