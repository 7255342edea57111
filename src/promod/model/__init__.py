"""ProMoD: the global target trajectory, local-path and perception features, the recurrent policy.

The paper's driver model, one concept per module (STYLE.md §1); training and the shipped bundles
live here too, the driver that runs a model in the closed loop in `drivers.promod_driver`.
"""
