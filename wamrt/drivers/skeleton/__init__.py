"""Skeleton sources: the user's hands and the raised-right-hand gesture (synthetic user, OpenNI recordings
through a depth hand tracker, recorded JSON Lines streams)."""
