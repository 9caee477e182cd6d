"""The ECU's description for measurement and calibration, as ``dbc/`` is the network's.

What an A2L file says about the ECU, generated from the ECU's own declarations
(:mod:`acc_ecu.params`, the measured variables): the memory image of the
calibration parameters and the measurement variables at fixed addresses
(:mod:`a2l.layout`), the XCP-on-CAN identifiers and the seed & key access
(:mod:`a2l.access`), and the A2L text itself (:mod:`a2l.writer`). The ECU's XCP
slave and the XCP master (pyxcp) both work from it, and nothing else.
"""
