"""`python -m calibration` and the `acc-hil` console script."""

from hilbase.lean import skip_asammdf

skip_asammdf()  # before anything imports python-can (hilbase.lean)

from calibration.cli import entry  # noqa: E402

if __name__ == "__main__":
    entry()
