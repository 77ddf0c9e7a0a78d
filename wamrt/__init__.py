"""wamrt: an asynchronous hardware-abstraction runtime for Barrett WAM arms.

The runtime core (config, zenoh bus, node lifecycle, CLI, systemd integration) lives in this package;
drivers, backends and learning live in the sub-packages of the same names.
"""

__version__ = "0.1.0"
