"""Turns fmu_src/ into FMUs: variable tables -> generated C + modelDescription.xml -> .fmu."""
