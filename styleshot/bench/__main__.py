"""`python -m styleshot.bench`: run the benchmarks' CLI."""

import sys

from styleshot.bench import main

sys.exit(main())
