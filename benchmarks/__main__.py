"""``python -m benchmarks``: flowcov_env beside MPE2 and VMAS in one Markdown table (see bench_env)."""

import sys

from benchmarks.bench_env import main

sys.exit(main())
