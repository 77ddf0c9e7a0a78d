"""The Barrett WAM driver: control, bus cycle and process around the puck protocol."""
