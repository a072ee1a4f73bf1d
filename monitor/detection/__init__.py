"""Detection: whole-belt observables, baselines, drift, isolation, causes, alerts."""
