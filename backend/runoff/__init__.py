"""Where a rain-to-inflow conversion starts: a hot start file, the chain of states saved by earlier
conversions (a folder per network, named by time), a warm-up of observed or forecast rain, or
empty; the ``[runoff]`` settings."""
