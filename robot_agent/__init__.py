"""A cooperative robot: the sans-IO protocol core and the process that drives it.

This package never imports pymunk (it sees the world only through sensing) nor
zenoh (the transport lives in ``hwrom_net``).
"""
