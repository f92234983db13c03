"""Independent references, written from the paper's equations without the FMUs' code:
``oracle`` (the rig ODE integrated by scipy, the linear analytic solution) and
``rig_emulator`` (synthetic rig data with withheld effects). Tests and benchmarks import them
as ``tests.reference``."""
