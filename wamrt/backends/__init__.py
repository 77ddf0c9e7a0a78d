"""Backends the WAM driver's CAN bus attaches to: python-can transports and the emulated arm.

Nothing here yet: the emulated pucks, safety module and socketcand server arrive with issue 3, the
MuJoCo plant with issue 4.
"""
