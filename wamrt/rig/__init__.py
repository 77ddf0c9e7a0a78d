"""Running a rig: launching processes, the operator's client, the demo and its plots."""
