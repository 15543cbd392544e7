"""Training utilities for ``flowcov_env`` (SB3 adaptors, training scripts)."""
