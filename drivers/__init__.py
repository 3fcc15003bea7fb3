"""Hardware drivers behind the driver interfaces, safety limits, watchdogs."""
