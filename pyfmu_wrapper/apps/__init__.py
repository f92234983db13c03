"""Applications built on the analyses: the paper reproduction, run-up/run-down with the
CVTController, and the sim-to-real gap diagnosis."""
