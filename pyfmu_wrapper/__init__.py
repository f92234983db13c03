"""pyfmu_wrapper: FMI co-simulation toolkit for the TMD with a CVT inerter.

One module per concern: ``fmus`` (locate, build, load, instantiate), ``cli``
(``python -m pyfmu_wrapper VERB``); masters, sweeps, linearisation and the diagnosis build
on ``fmus``.
"""

__version__ = "0.1.0"
