"""``acc-hil xcp``: the master side of live calibration and measurement, through pyxcp."""
