"""`python -m ssct_drjit.cli ...` is `ssct ...`."""
import sys

from . import main

sys.exit(main())
