import sys

from sphwarp.ui.cli import main

sys.exit(main())
