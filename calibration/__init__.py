"""The tool the engineer drives: the acc-hil CLI, run launchers, summaries and reports."""

import hilbase  # noqa: F401  (single-threaded BLAS before numpy loads)
