"""Several units in one session: the set window (see :mod:`.window`)."""
