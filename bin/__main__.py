"""`python -m gcbha ...` is `gcbha ...`."""
import sys

from gcbha.main import main

sys.exit(main())
