"""Recordings: every tick to MCAP (`recorder`), the scene in Foxglove's schemas
(`foxglove`), and a recording's leader samples played back (`replay`)."""
