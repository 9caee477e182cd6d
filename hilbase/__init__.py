"""Infrastructure both boxes use: user errors, typed TOML parameters, the fixed-tick clock.

None of it carries state or knowledge of the other box; the ECU and the simulator
still share nothing but the network (``dbc``).
"""

import os

# The ECU's and the simulator's matrices are 3x3 to a few hundred rows: BLAS threads only add
# contention on a 2-core box (256 small dlqr designs took 6 s instead of 0.2 s with them). It
# must be set before numpy loads, hence here, imported first by every process's package.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
