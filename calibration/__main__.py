"""`python -m calibration` is `acc-hil`."""

from calibration.cli import entry

entry()
