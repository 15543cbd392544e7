"""Benchmark suite for flowcov_env.

``benchmarks.peers`` holds the shared harness (:func:`~benchmarks.peers.measure_parallel_env`,
:func:`~benchmarks.peers.run_in_subprocess`, :class:`~benchmarks.peers.BenchResult`) and the
peer environments we compare against (MPE2 ``simple_spread_v4`` and VMAS ``simple_spread``).

Run ``python -m benchmarks.peers`` for a Markdown table of the peers.

This package deliberately imports nothing at import time, so that ``python -m benchmarks.peers``
does not trigger a double-import warning and spawned measurement workers start from a bare
interpreter.
"""
