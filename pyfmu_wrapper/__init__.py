"""pyfmu_wrapper: FMI co-simulation toolkit for the TMD with a CVT inerter.

One module per concern: ``fmus`` (locate, build, load, instantiate the FMUs), ``relations``
(the closed-form relations: forcing frequency, eqs 10-11, the linear steady state),
``master`` (the co-simulation master), ``analysis`` (period maps, steady states, FRCs, dask
sweeps, linearisation), ``apps`` (paper reproduction, run-up, diagnosis, the controller's
ratio table) and ``cli`` (``python -m pyfmu_wrapper VERB``, one module per verb). The data
flow is drawn in docs/architecture.md.
"""

__version__ = "0.1.0"
