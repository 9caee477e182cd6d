"""The tool the engineer drives: the ``acc-hil`` CLI, run launchers, summaries and reports."""
