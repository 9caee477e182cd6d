"""The world the ECU is tested against: vehicle, traffic, sensors, driver, scenarios."""

import hilbase  # noqa: F401  (single-threaded BLAS before numpy loads)
