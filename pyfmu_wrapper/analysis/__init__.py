"""Analyses on the FMUs: periodic steady states (shooting on the period map), frequency
response curves and the envelope, dask sweeps, and the python-control linearisation."""
