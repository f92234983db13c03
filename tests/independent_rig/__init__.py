"""Independent rig emulator: synthetic measured frequency-response data of the TMD/CVT rig.

Written from the paper and physical mechanisms only (own equations, integrator and steady-state
solver); see README.md in this folder.
"""
