import sys

from tools.faults.campaign import main

sys.exit(main())
