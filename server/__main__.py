import sys

from server.cli import main

if __name__ == "__main__":  # not when a planning worker (spawned) imports it
    sys.exit(main())
