"""Drivers: skeleton sources (synthetic, OpenNI recordings, JSONL) and the WAM driver (puck protocol).

Nothing here yet: the puck protocol codec arrives with issue 3, the WAM driver with issue 5 and the
skeleton sources with issue 6.
"""
