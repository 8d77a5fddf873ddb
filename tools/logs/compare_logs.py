"""Compare two rig logs payload by payload: rig.logs.compare, run from a checkout.

    python tools/logs/compare_logs.py before.mcap after.mcap
"""
import sys

from rig.logs.compare import main

if __name__ == "__main__":
    sys.exit(main())
