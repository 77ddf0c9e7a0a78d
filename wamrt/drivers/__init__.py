"""Drivers: the puck protocol (:mod:`wamrt.drivers.puck`), WAM kinematics, and (issues 5 and 6) the WAM
driver and the skeleton sources."""
