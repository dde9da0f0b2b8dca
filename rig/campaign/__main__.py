"""``python -m rig.campaign``: the command line is `rig.campaign.command`."""

import sys

from rig.campaign.command import console_main

if __name__ == "__main__":
    sys.exit(console_main())
