"""The run: a scene built into a session (`session`), its tick (`loop`, `tick`), what acts on
every tick (`handling`, `motion`), what judges it (`judges`, `metrics`), its pacing to the
wall clock (`pacing`) and a run in one call (`runner`)."""
