"""Learning: reward, time alignment, REPS and DMP exploration (HGL, AL, HGAL). Arrives with issue 8."""
