"""ProMoD: the global target trajectory, local-path and perception features, the recurrent policy."""
