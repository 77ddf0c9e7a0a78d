"""The host's side of the hardware: the WAM driver (:mod:`.wam`) and the skeleton driver (:mod:`.skeleton`)."""
