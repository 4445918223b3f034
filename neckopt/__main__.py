"""`python -m neckopt`: the same command line as `neckopt`."""
import sys

try:
    from .cli import entry
except KeyboardInterrupt:        # Ctrl-C before main() installs its handler
    sys.stderr.write("interrupted\n")
    sys.exit(130)

entry()
