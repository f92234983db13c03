"""Sim-to-real gap diagnosis: where the nominal model misses the rig data, which
unmodelled effect explains it (held out, half a setting at a time), and how far it shrinks.

Modules: data (CSV format + validation), effects (the effect library's parameters),
fitting (model evaluation, surrogates over effect magnitude, cross-validation, verdict),
report (diagnosis.json, Markdown + PNG)."""
