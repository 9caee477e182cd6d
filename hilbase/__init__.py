"""Infrastructure both boxes use: user errors, typed TOML parameters, the fixed-tick clock.

None of it carries state or knowledge of the other box; the ECU and the simulator
still share nothing but the network (``dbc``).
"""
