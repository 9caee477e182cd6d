"""The ACC ECU: what would be flashed on the real box (node, stack, controllers, calibration)."""

import hilbase  # noqa: F401  (single-threaded BLAS before numpy loads)
